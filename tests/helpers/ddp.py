"""Helpers of the tests that spawn DDP ranks (gloo on CPUs): a free port, and a rank's exit."""

from __future__ import annotations

import os
import socket
import sys


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (for ``MASTER_PORT``)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def leave_rank() -> None:
    """End a spawned DDP test rank at once, its results already on disk, without running destructors.

    ``ProcessGroupGloo``'s destructor joins its worker threads while the main thread holds the GIL,
    and a worker thread still releasing a finished all-reduce needs the GIL: on a loaded machine a
    rank deadlocked there at exit (seen in a CI-like run on two busy cores, native stack in
    ``~ProcessGroupGloo`` → ``std::thread::join``). ``mp.spawn`` reads exit code 0 as success.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
