"""Shared fixtures: small procedural datasets built once per test session."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

from adr1.data.store import DatasetStore
from adr1.world.generate import generate
from adr1.world.simulate import WorldConfig

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
"""The read-only reference folder beside the project (real Occ3D frame, NAVSIM anchors)."""
OCC3D_SAMPLE = SHARED / "data" / "occ3d-nuscenes-sample" / "29796060110c4163b07f06eff4af0753" / "labels.npz"
NAVSIM_ANCHORS = SHARED / "data" / "navsim-anchors" / "kmeans_navsim_traj_20.npy"

# One intra-op thread per test process: the suite runs one process per core (pytest -n auto), and
# more threads than cores make small torch ops wait on each other (40x slower, measured here).
# The nuscenes-devkit extra's environment has no torch.
if importlib.util.find_spec("torch") is not None:
    import torch

    torch.set_num_threads(1)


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


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> DatasetStore:
    """Three procedural logs at the ``tiny`` preset (seed 11), every long-tail family allowed, stride 4 (the test log too)."""
    root = tmp_path_factory.mktemp("tiny_dataset")
    generate(root, "tiny", logs=3, seed=11, workers=1, stride=4, test_stride=4, config=WorldConfig(long_tail_rate=1.0),
             progress=False)
    return DatasetStore.open(root)
