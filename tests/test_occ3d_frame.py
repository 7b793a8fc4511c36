"""load_occ3d_labels on the real Occ3D-nuScenes frame in ../shared, and its clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adr1.io.npz import ClipFileError, npz_bytes
from adr1.occ3d.frame import load_occ3d_labels

HISTOGRAM = {0: 169, 1: 82, 3: 974, 4: 1749, 6: 83, 11: 8433, 13: 2610, 14: 1007, 15: 5286, 16: 18699, 17: 600908}


def test_real_frame(occ3d_sample: Path) -> None:
    semantics, mask_lidar, mask_camera = load_occ3d_labels(occ3d_sample)
    assert semantics.dtype == np.uint8 and semantics.shape == (200, 200, 16)
    ids, counts = np.unique(semantics, return_counts=True)
    assert dict(zip(ids.tolist(), counts.tolist())) == HISTOGRAM
    assert mask_lidar.dtype == bool and mask_camera.dtype == bool and mask_camera.shape == (200, 200, 16)
    assert mask_camera.mean() == pytest.approx(0.068, abs=0.001)
    assert (semantics[:, :, 1:] != 11).all()  # drivable surface only at z index 0


def _labels(**overrides: np.ndarray) -> dict[str, np.ndarray]:
    arrays = {
        "semantics": np.full((200, 200, 16), 17, np.uint8),
        "mask_lidar": np.ones((200, 200, 16), np.uint8),
        "mask_camera": np.zeros((200, 200, 16), np.uint8),
    }
    arrays.update(overrides)
    return arrays


def test_synthetic_frame_masks_become_bool(tmp_path: Path) -> None:
    path = tmp_path / "labels.npz"
    np.savez_compressed(path, **_labels())
    semantics, lidar, camera = load_occ3d_labels(path)
    assert (semantics == 17).all() and lidar.all() and not camera.any() and lidar.dtype == bool


@pytest.mark.parametrize(
    ("arrays", "message"),
    [
        (_labels(semantics=np.zeros((200, 200, 8), np.uint8)), r"field 'semantics' must be uint8\[200, 200, 16\].*\[200, 200, 8\]"),
        (_labels(semantics=np.zeros((200, 200, 16), np.int64)), r"field 'semantics' must be uint8.*int64"),
        (_labels(semantics=np.full((200, 200, 16), 18, np.uint8)), r"field 'semantics'.*\[18\]"),
        (_labels(mask_lidar=np.full((200, 200, 16), 2, np.uint8)), r"field 'mask_lidar' must hold only 0 and 1"),
        ({k: v for k, v in _labels().items() if k != "mask_camera"}, r"missing field 'mask_camera'"),
    ],
)
def test_bad_files_name_the_file_and_field(tmp_path: Path, arrays: dict[str, np.ndarray], message: str) -> None:
    path = tmp_path / "labels.npz"
    path.write_bytes(npz_bytes(arrays))
    with pytest.raises(ClipFileError, match=rf"labels\.npz.*{message}"):
        load_occ3d_labels(path)


def test_truncated_and_missing_files(tmp_path: Path) -> None:
    path = tmp_path / "labels.npz"
    data = npz_bytes(_labels())
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ClipFileError, match=r"labels\.npz.*truncated or corrupt"):
        load_occ3d_labels(path)
    with pytest.raises(FileNotFoundError, match=r"absent\.npz"):
        load_occ3d_labels(tmp_path / "absent.npz")
