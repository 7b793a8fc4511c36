"""Conversion of voxel arrays between grids that cover the same metric range.

Two grids are convertible when their lower and upper corners (metres) agree and, along
each axis, one shape divides the other. Along an axis where the destination is coarser
each destination voxel pools a block of source voxels; where it is finer each source
voxel is repeated (nearest). Arrays index ``[..., x, y, z]``: any leading axes (time,
batch) are carried through unchanged, and the result is always a new array.

Semantics pool by class priority: an object class (0..10, 15, 16) wins over a ground class
(11..14), ground over free (17); inside the winning tier the most frequent class wins and
ties go to the lower id.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from adr1.occupancy.classes import GROUND, NUM_CLASSES, OBSTACLE, check_class_ids
from adr1.occupancy.grid import GridMismatchError, GridSpec

_RANGE_TOL = 1e-6

_TIER = np.zeros(NUM_CLASSES, dtype=np.int64)
_TIER[list(OBSTACLE)] = 2
_TIER[list(GROUND)] = 1


def conversion_factors(src: GridSpec, dst: GridSpec) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """Per-axis ``(down, up)`` integer factors turning ``src`` into ``dst``.

    ``down[a] = src.shape[a] / dst.shape[a]`` where ``dst`` is coarser along axis ``a``
    (else 1), ``up[a] = dst.shape[a] / src.shape[a]`` where it is finer (else 1). Raises
    :class:`GridMismatchError` when the ranges differ or a ratio is not an integer.
    """
    where = f"cannot convert grid {src.describe()} to {dst.describe()}"
    for name, a, b in (("lower corner", src.range_min, dst.range_min), ("upper corner", src.range_max, dst.range_max)):
        if not np.allclose(a, b, atol=_RANGE_TOL, rtol=0.0):
            raise GridMismatchError(f"{where}: the {name}s differ ({tuple(a)} vs {tuple(b)} m); conversion needs the same metric range")
    down, up = [1, 1, 1], [1, 1, 1]
    for axis, (s, d) in enumerate(zip(src.shape, dst.shape)):
        if s % d == 0:
            down[axis] = s // d
        elif d % s == 0:
            up[axis] = d // s
        else:
            raise GridMismatchError(f"{where}: axis {'xyz'[axis]} has {s} vs {d} voxels, not an integer ratio")
    return (down[0], down[1], down[2]), (up[0], up[1], up[2])


def _check_input(array: np.ndarray, src: GridSpec, where: str) -> None:
    if array.ndim < 3:
        raise GridMismatchError(f"{where}: expected [..., X, Y, Z], got shape {tuple(array.shape)}")
    src.check_array(array, where, leading=array.ndim - 3)


def _blocks(array: np.ndarray, down: tuple[int, int, int]) -> np.ndarray:
    """``array`` [..., X, Y, Z] as [..., X/fx, Y/fy, Z/fz, fx*fy*fz] pooling blocks."""
    lead = array.shape[:-3]
    (X, Y, Z), (fx, fy, fz) = array.shape[-3:], down
    n = len(lead)
    split = array.reshape(*lead, X // fx, fx, Y // fy, fy, Z // fz, fz)
    moved = np.moveaxis(split, (n + 1, n + 3, n + 5), (-3, -2, -1))
    return moved.reshape(*lead, X // fx, Y // fy, Z // fz, fx * fy * fz)


def _repeat(array: np.ndarray, up: tuple[int, int, int]) -> np.ndarray:
    """``array`` with each voxel repeated ``up`` times per axis; always a new array."""
    if up == (1, 1, 1):
        return array.copy()
    n = array.ndim - 3
    for axis, f in enumerate(up):
        if f > 1:
            array = np.repeat(array, f, axis=n + axis)
    return array


def convert_semantics(semantics: np.ndarray, src: GridSpec, dst: GridSpec) -> np.ndarray:
    """Semantics [..., X, Y, Z] (class ids 0..17) on ``src`` resampled onto ``dst``.

    Coarser axes pool by class priority (object > ground > free, then most frequent, then
    lower id); finer axes repeat. Keeps the dtype.
    """
    _check_input(semantics, src, "convert_semantics semantics")
    check_class_ids(semantics, "convert_semantics semantics")
    down, up = conversion_factors(src, dst)
    out = semantics
    if down != (1, 1, 1):
        blocks = _blocks(semantics, down)
        flat = blocks.reshape(-1, blocks.shape[-1]).astype(np.int64)
        n, size = flat.shape
        codes = (np.arange(n)[:, None] * NUM_CLASSES + flat).ravel()
        counts = np.bincount(codes, minlength=n * NUM_CLASSES).reshape(n, NUM_CLASSES)
        key = np.where(counts > 0, _TIER * (size + 1) + counts, -1)
        out = key.argmax(axis=1).astype(semantics.dtype).reshape(blocks.shape[:-1])
    return _repeat(out, up)


def convert_mask(mask: np.ndarray, src: GridSpec, dst: GridSpec, reduce: Literal["any", "all"] = "any") -> np.ndarray:
    """Boolean channel [..., X, Y, Z] on ``src`` resampled onto ``dst``.

    A pooled voxel is True when ``any`` (the ego channel) or ``all`` (a ``valid`` mask) of
    its block is; finer axes repeat.
    """
    _check_input(mask, src, "convert_mask mask")
    if mask.dtype != np.bool_:
        raise ValueError(f"convert_mask: mask must be bool, got dtype {mask.dtype}")
    if reduce not in ("any", "all"):
        raise ValueError(f"convert_mask: reduce must be 'any' or 'all', got {reduce!r}")
    down, up = conversion_factors(src, dst)
    out = mask
    if down != (1, 1, 1):
        blocks = _blocks(mask, down)
        out = np.any(blocks, axis=-1) if reduce == "any" else np.all(blocks, axis=-1)
    return _repeat(out, up)


def _mode_nonzero(flat: np.ndarray) -> np.ndarray:
    """Per row of ``flat`` [N, B]: the most frequent non-zero value (ties to the lower), else 0."""
    pooled = np.zeros(flat.shape[0], dtype=flat.dtype)
    rows, cols = np.nonzero(flat)
    if rows.size == 0:
        return pooled
    ids = flat[rows, cols]
    order = np.lexsort((ids, rows))
    rows, ids = rows[order], ids[order]
    starts = np.flatnonzero(np.r_[True, (rows[1:] != rows[:-1]) | (ids[1:] != ids[:-1])])
    run_rows, run_ids, run_len = rows[starts], ids[starts], np.diff(np.r_[starts, rows.size])
    best = np.lexsort((run_ids, -run_len, run_rows))
    first = best[np.r_[True, run_rows[best][1:] != run_rows[best][:-1]]]
    pooled[run_rows[first]] = run_ids[first]
    return pooled


def convert_instances(instances: np.ndarray, src: GridSpec, dst: GridSpec) -> np.ndarray:
    """Instance ids [..., X, Y, Z] (0 = none) on ``src`` resampled onto ``dst``.

    A pooled voxel takes the most frequent non-zero id in its block (ties to the lower id),
    0 when the block has none; finer axes repeat. Keeps the dtype.
    """
    _check_input(instances, src, "convert_instances instances")
    if instances.dtype.kind not in "ui":
        raise ValueError(f"convert_instances: instance ids must be integers, got dtype {instances.dtype}")
    down, up = conversion_factors(src, dst)
    out = instances
    if down != (1, 1, 1):
        blocks = _blocks(instances, down)
        pooled = _mode_nonzero(blocks.reshape(-1, blocks.shape[-1]))
        out = pooled.reshape(blocks.shape[:-1])
    return _repeat(out, up)
