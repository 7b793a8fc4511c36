"""Shared fixtures: small procedural datasets built once per test session."""

from __future__ import annotations

from pathlib import Path

import importlib.util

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


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> DatasetStore:
    """Three procedural logs at the ``tiny`` preset (seed 11), every long-tail family allowed, stride 4 (the test log too)."""
    root = tmp_path_factory.mktemp("tiny_dataset")
    generate(root, "tiny", logs=3, seed=11, workers=1, stride=4, test_stride=4, config=WorldConfig(long_tail_rate=1.0),
             progress=False)
    return DatasetStore.open(root)
