"""Shared fixtures: small procedural datasets built once per test session, and the shared reference data.

Builders and paths shared by several test files live in ``tests/helpers/``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from adr1.data.store import DatasetStore
from adr1.world.generate import generate
from adr1.world.simulate import WorldConfig
from helpers.paths import OCC3D_SAMPLE, SHARED_DATA

# One intra-op thread per test process: the suite runs one process per core (pytest -n auto), and
# more threads than cores make small torch ops wait on each other (40x slower, measured here).
# The nuscenes-devkit extra's environment has no torch.
if importlib.util.find_spec("torch") is not None:
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The read-only reference data folder (:data:`helpers.paths.SHARED_DATA`); the test is skipped without it."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"the shared reference data is not at {SHARED_DATA} (set ADR1_SHARED to the folder that holds data/)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def occ3d_sample(shared_data: Path) -> Path:
    """The one real Occ3D-nuScenes ``labels.npz`` every test of real data opens; the test is skipped without it."""
    if not OCC3D_SAMPLE.is_file():
        pytest.skip(f"the real Occ3D sample frame is not at {OCC3D_SAMPLE}")
    return OCC3D_SAMPLE


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> DatasetStore:
    """Three procedural logs at the ``tiny`` preset (seed 11), every long-tail family allowed, stride 4 (the test log too)."""
    root = tmp_path_factory.mktemp("tiny_dataset")
    generate(root, "tiny", logs=3, seed=11, workers=1, stride=4, test_stride=4, config=WorldConfig(long_tail_rate=1.0), progress=False)
    return DatasetStore.open(root)
