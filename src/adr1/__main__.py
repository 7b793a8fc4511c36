"""``python -m adr1`` and ``torchrun ... -m adr1``: the ``adr1`` command (:func:`adr1.cli.main`)."""

import sys

from adr1.cli import main

if __name__ == "__main__":
    sys.exit(main())
