"""The voxel grid every stage shares.

Arrays index ``[x, y, z]`` in a right-handed frame (x forward, y left, z up, metres).
Voxel ``i`` along an axis spans ``[range_min + i * voxel, range_min + (i + 1) * voxel)``
and its centre is ``range_min + (i + 0.5) * voxel``. Nothing else in the project
hard-codes a grid size: it always comes from a :class:`GridSpec`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adr1.config import Config
from adr1.errors import Adr1Error, did_you_mean


class GridMismatchError(Adr1Error, ValueError):
    """Two artefacts that must share a grid do not."""


@dataclass(frozen=True)
class GridSpec(Config):
    """Shape, voxel size and lower corner of a voxel grid.

    ``shape`` is ``(X, Y, Z)`` voxels, ``voxel`` the edge length in metres along
    ``(x, y, z)``, ``range_min`` the lower corner in metres. The upper corner is
    ``range_min + shape * voxel``.
    """

    shape: tuple[int, int, int]
    voxel: tuple[float, float, float]
    range_min: tuple[float, float, float]
    name: str = "custom"

    def __post_init__(self) -> None:
        if len(self.shape) != 3 or any(int(s) != s or s <= 0 for s in self.shape):
            raise ValueError(f"GridSpec.shape must be three positive integers, got {self.shape}")
        if len(self.voxel) != 3 or any(not (v > 0 and math.isfinite(v)) for v in self.voxel):
            raise ValueError(f"GridSpec.voxel must be three positive sizes in metres, got {self.voxel}")
        if len(self.range_min) != 3 or any(not math.isfinite(r) for r in self.range_min):
            raise ValueError(f"GridSpec.range_min must be three finite numbers, got {self.range_min}")
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        object.__setattr__(self, "voxel", tuple(float(v) for v in self.voxel))
        object.__setattr__(self, "range_min", tuple(float(r) for r in self.range_min))

    @property
    def range_max(self) -> tuple[float, float, float]:
        """Upper corner in metres."""
        return tuple(r + s * v for r, s, v in zip(self.range_min, self.shape, self.voxel))  # type: ignore[return-value]

    @property
    def bev_shape(self) -> tuple[int, int]:
        """``(X, Y)``: the shape of a bird's-eye-view raster of this grid."""
        return self.shape[0], self.shape[1]

    def centers(self, axis: int) -> np.ndarray:
        """Voxel-centre coordinates in metres along ``axis`` (0 = x, 1 = y, 2 = z)."""
        return self.range_min[axis] + (np.arange(self.shape[axis]) + 0.5) * self.voxel[axis]

    def edges(self, axis: int) -> np.ndarray:
        """The ``shape[axis] + 1`` voxel boundaries in metres along ``axis``."""
        return self.range_min[axis] + np.arange(self.shape[axis] + 1) * self.voxel[axis]

    def xy_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Column-centre coordinates ``(cx, cy)``, each float64[X, Y], in metres."""
        return np.meshgrid(self.centers(0), self.centers(1), indexing="ij")

    def index_of(self, coord: np.ndarray | float, axis: int) -> np.ndarray:
        """Index of the voxel containing ``coord`` (metres) along ``axis``; may be out of range."""
        return np.floor((np.asarray(coord, dtype=np.float64) - self.range_min[axis]) / self.voxel[axis]).astype(np.int64)

    def z_index_of(self, z: np.ndarray | float) -> np.ndarray:
        """Index of the z level containing height ``z`` (metres), clipped to the grid."""
        return np.clip(self.index_of(z, 2), 0, self.shape[2] - 1)

    def contains_xy(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``xy`` (float[..., 2], metres) lie inside the grid's x/y range."""
        xy = np.asarray(xy, dtype=np.float64)
        lo, hi = self.range_min, self.range_max
        return (xy[..., 0] >= lo[0]) & (xy[..., 0] < hi[0]) & (xy[..., 1] >= lo[1]) & (xy[..., 1] < hi[1])

    def same_as(self, other: GridSpec) -> bool:
        """Equal shape, voxel and range (names may differ)."""
        return (
            self.shape == other.shape
            and np.allclose(self.voxel, other.voxel, atol=1e-9)
            and np.allclose(self.range_min, other.range_min, atol=1e-9)
        )

    def require_same(self, other: GridSpec, where: str) -> None:
        """Raise :class:`GridMismatchError` naming ``where`` unless ``other`` is this grid."""
        if not self.same_as(other):
            raise GridMismatchError(f"{where}: grid {other.describe()} does not match expected {self.describe()}")

    def check_array(self, array: np.ndarray, where: str, leading: int = 0) -> None:
        """Raise a clear error unless ``array``'s last three axes are this grid's shape.

        ``leading`` is the number of axes expected before ``[X, Y, Z]`` (for example 1 for
        ``[T, X, Y, Z]``).
        """
        want = (leading + 3,)
        if array.ndim != want[0] or tuple(array.shape[-3:]) != self.shape:
            raise GridMismatchError(
                f"{where}: shape {tuple(array.shape)} does not match grid {self.describe()}"
                f" (expected {leading} leading axes then {self.shape})"
            )

    def describe(self) -> str:
        """Short human-readable form, for error messages and summaries."""
        vox = self.voxel[0] if len(set(self.voxel)) == 1 else self.voxel
        return f"{self.name} {self.shape[0]}x{self.shape[1]}x{self.shape[2]} @ {vox} m from {self.range_min}"

    def to_array(self) -> np.ndarray:
        """float64[9]: shape, voxel, range_min — the form stored inside ``.npz`` files."""
        return np.array([*self.shape, *self.voxel, *self.range_min], dtype=np.float64)

    @classmethod
    def from_array(cls, a: np.ndarray, name: str = "custom") -> GridSpec:
        """Inverse of :meth:`to_array`."""
        a = np.asarray(a, dtype=np.float64).reshape(-1)
        if a.shape != (9,):
            raise ValueError(f"grid array must have 9 numbers (shape, voxel, range_min), got {a.shape[0]}")
        return cls(shape=tuple(round(v) for v in a[:3]), voxel=tuple(a[3:6]), range_min=tuple(a[6:9]), name=name)


OCC3D = GridSpec(shape=(200, 200, 16), voxel=(0.4, 0.4, 0.4), range_min=(-40.0, -40.0, -1.0), name="occ3d")
"""The Occ3D-nuScenes grid: 200x200x16 at 0.4 m, x/y in [-40, 40] m, z in [-1, 5.4] m."""

TINY = GridSpec(shape=(100, 100, 8), voxel=(0.8, 0.8, 0.8), range_min=(-40.0, -40.0, -1.0), name="tiny")
"""The CPU preset: the same range as Occ3D at 0.8 m (100x100x8)."""

GRID_PRESETS: dict[str, GridSpec] = {"occ3d": OCC3D, "tiny": TINY}


def grid_preset(name: str) -> GridSpec:
    """The named grid preset (``occ3d`` or ``tiny``)."""
    try:
        return GRID_PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown grid preset {name!r}{did_you_mean(name, GRID_PRESETS)}; choose one of {sorted(GRID_PRESETS)}") from None


def grid_from_name_and_array(name: str, a: np.ndarray) -> GridSpec:
    """A grid read from a file: the stored numbers, named after the preset they match."""
    spec = GridSpec.from_array(a, name=name)
    preset = GRID_PRESETS.get(name)
    return preset if preset is not None and preset.same_as(spec) else spec
