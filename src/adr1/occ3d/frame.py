"""Reading one Occ3D-nuScenes ground-truth frame (``gts/<scene>/<sample_token>/labels.npz``).

The frame is in its own ego frame (x forward, y left, z up, metres) on the
:data:`~adr1.occupancy.grid.OCC3D` grid (200x200x16 at 0.4 m, x/y in [-40, 40] m,
z in [-1, 5.4] m), indexed ``[x, y, z]``. Bringing it into a clip's anchor frame is the
full reader's job, not this module's.
"""

from __future__ import annotations

import os

import numpy as np

from adr1.io.npz import ClipFileError, NpzReader
from adr1.occupancy.classes import check_class_ids
from adr1.occupancy.grid import OCC3D

OCC3D_LABEL_KEYS: tuple[str, ...] = ("semantics", "mask_lidar", "mask_camera")
"""The fields of an Occ3D ``labels.npz``."""


def load_occ3d_labels(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(semantics, mask_lidar, mask_camera)`` of one Occ3D-nuScenes ``labels.npz``.

    ``semantics`` is uint8[200, 200, 16] with class ids 0..17 (17 = free); the masks are
    returned as bool[200, 200, 16] (True = voxel observed by the lidar / visible from a
    camera), converted from the file's 0/1 uint8. Raises ``FileNotFoundError`` for a missing
    file and :class:`ClipFileError` naming the file and the field for a truncated or corrupt
    file, a missing field, a wrong dtype or shape (checked on the fields' headers, before any
    data is read or decompressed), a class id >= 18 or a mask value other than 0 / 1. Reads no
    pickles.
    """
    with NpzReader(path) as reader:
        for key in OCC3D_LABEL_KEYS:
            dtype, shape = reader.declared(key)
            allowed = (np.uint8,) if key == "semantics" else (np.uint8, np.bool_)
            if dtype not in allowed or shape != OCC3D.shape:
                raise ClipFileError(
                    f"file {path}: field {key!r} must be {' or '.join(np.dtype(d).name for d in allowed)}"
                    f"{list(OCC3D.shape)} (the Occ3D grid), got {dtype.name}{list(shape)}"
                )
        arrays = {key: reader.get(key) for key in OCC3D_LABEL_KEYS}
    try:
        check_class_ids(arrays["semantics"], f"file {path}: field 'semantics'")
    except ValueError as err:
        raise ClipFileError(str(err)) from None
    masks = []
    for key in OCC3D_LABEL_KEYS[1:]:
        mask = arrays[key]
        if mask.dtype == np.uint8 and mask.size and int(mask.max()) > 1:
            raise ClipFileError(f"file {path}: field {key!r} must hold only 0 and 1, found {int(mask.max())}")
        masks.append(mask.astype(bool, copy=False))
    return arrays["semantics"], masks[0], masks[1]
