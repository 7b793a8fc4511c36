"""Rigid poses and the rigid warp of voxel volumes between frames.

Frames are right-handed, x forward, y left, z up, metres; yaw is in radians,
counter-clockwise from +x. A planar pose ``(x, y, yaw)`` places a child frame (an ego
frame) in a parent frame (the anchor or world frame), and its matrix maps points given in
the child frame into the parent frame.

The warp is the paper's ``O'(v') = O(T v')`` with nearest-label resampling:
:func:`warp_volume` takes ``T`` mapping points of the *output* frame into the *input*
frame, and output voxel ``v'`` takes the label of the input voxel that contains ``T v'``
(the one whose centre is nearest). Typical transforms:

- a frame stored in its own ego frame ``k`` brought into the anchor frame:
  ``anchor_transforms(world_from_ego, anchor)[k]``;
- an anchor-frame volume seen from the ego at anchor-frame pose ``p``: ``pose_to_matrix(*p)``;
- a counterfactual ego at anchor pose ``p_new`` seeing the world logged around the ego at
  ``p_old``: ``pose_to_matrix(*relative_pose(p_old, p_new))``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from adr1.occupancy.grid import GridSpec

WarpMethod = Literal["auto", "planar", "general"]

_PLANAR_TOL = 1e-9
_RIGID_TOL = 1e-6


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles (radians) wrapped into ``[-pi, pi]``."""
    angle = np.asarray(angle, dtype=np.float64)
    return np.arctan2(np.sin(angle), np.cos(angle))


def se2_matrix(pose: np.ndarray) -> np.ndarray:
    """Homogeneous SE(2) matrices float64[..., 3, 3] of poses float[..., 3] ``(x, y, yaw)``.

    Each matrix maps points ``(x, y, 1)`` given in the pose's frame into its parent frame.
    """
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape[-1:] != (3,):
        raise ValueError(f"poses must be float[..., 3] (x, y, yaw), got shape {pose.shape}")
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    m = np.zeros((*pose.shape[:-1], 3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = c, -s, pose[..., 0]
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = s, c, pose[..., 1]
    m[..., 2, 2] = 1.0
    return m


def pose_to_matrix(x: np.ndarray | float, y: np.ndarray | float, yaw: np.ndarray | float, z: np.ndarray | float = 0.0) -> np.ndarray:
    """Homogeneous SE(3) matrices float64[..., 4, 4] of planar poses (metres, radians).

    The rotation is ``yaw`` about +z; the arguments broadcast against each other. Each
    matrix maps points in the pose's frame into its parent frame.
    """
    x, y, yaw, z = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (x, y, yaw, z)))
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.zeros((*x.shape, 4, 4))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 3] = c, -s, x
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 3] = s, c, y
    m[..., 2, 2], m[..., 2, 3] = 1.0, z
    m[..., 3, 3] = 1.0
    return m


def matrix_to_pose(matrix: np.ndarray) -> np.ndarray:
    """Planar poses float64[..., 3] ``(x, y, yaw)`` of SE(2) [..., 3, 3] or SE(3) [..., 4, 4] matrices.

    For SE(3) the yaw is the heading of the rotated x axis projected onto the xy plane;
    z, roll and pitch are dropped.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape[-2:] not in ((3, 3), (4, 4)):
        raise ValueError(f"expected [..., 3, 3] or [..., 4, 4] matrices, got shape {matrix.shape}")
    n = matrix.shape[-1] - 1
    yaw = np.arctan2(matrix[..., 1, 0], matrix[..., 0, 0])
    return np.stack([matrix[..., 0, n], matrix[..., 1, n], yaw], axis=-1)


def matrix_from_quaternion(translation: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """SE(3) matrix float64[4, 4] from a translation ``(x, y, z)`` (metres) and a unit quaternion ``(w, x, y, z)``.

    This is how nuScenes / Occ3D store ego poses (ego frame to world frame). The quaternion
    is normalised; a zero or non-finite one raises ``ValueError``.
    """
    t = np.asarray(translation, dtype=np.float64)
    q = np.asarray(rotation, dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,):
        raise ValueError(f"expected translation float[3] and quaternion float[4] (w, x, y, z), got {t.shape} and {q.shape}")
    norm = float(np.linalg.norm(q))
    if not (np.isfinite(t).all() and np.isfinite(norm) and norm > 1e-12):
        raise ValueError(f"invalid pose: translation {t.tolist()}, quaternion {q.tolist()}")
    w, x, y, z = q / norm
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = t
    return m


def invert_transform(matrix: np.ndarray) -> np.ndarray:
    """Inverse of rigid homogeneous matrices float[..., n+1, n+1] (SE(2) or SE(3)): ``[R^T, -R^T t]``."""
    matrix = np.asarray(matrix, dtype=np.float64)
    n = matrix.shape[-1] - 1
    rt = np.swapaxes(matrix[..., :n, :n], -1, -2)
    inv = np.zeros_like(matrix)
    inv[..., :n, :n] = rt
    inv[..., :n, n] = -np.einsum("...ij,...j->...i", rt, matrix[..., :n, n])
    inv[..., n, n] = 1.0
    return inv


def compose_poses(base: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Poses ``local`` (given in the frame of pose ``base``) expressed in ``base``'s parent frame.

    Both are float[..., 3] ``(x, y, yaw)`` and broadcast; the yaw is wrapped to ``[-pi, pi]``.
    """
    base = np.asarray(base, dtype=np.float64)
    local = np.asarray(local, dtype=np.float64)
    c, s = np.cos(base[..., 2]), np.sin(base[..., 2])
    x = base[..., 0] + c * local[..., 0] - s * local[..., 1]
    y = base[..., 1] + s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y, wrap_angle(base[..., 2] + local[..., 2])], axis=-1)


def relative_pose(base: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Poses ``pose`` expressed in the frame of pose ``base``; both given in one common frame.

    Both are float[..., 3] ``(x, y, yaw)`` and broadcast; inverse of :func:`compose_poses`:
    ``compose_poses(base, relative_pose(base, pose)) == pose``.
    """
    base = np.asarray(base, dtype=np.float64)
    pose = np.asarray(pose, dtype=np.float64)
    c, s = np.cos(base[..., 2]), np.sin(base[..., 2])
    dx, dy = pose[..., 0] - base[..., 0], pose[..., 1] - base[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(pose[..., 2] - base[..., 2])], axis=-1)


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a rigid transform to points (metres); returns float64 of ``points``' shape.

    ``transform`` is one pose float[3] ``(x, y, yaw)`` or SE(2) matrices float[..., 3, 3],
    both acting on ``points`` float[..., 2]; or SE(3) matrices float[..., 4, 4] acting on
    float[..., 3]. Leading axes of matrices and points broadcast NumPy-style, so per-frame
    matrices [T, 3, 3] apply to points [T, N, 2] as ``transform[:, None]``.
    """
    transform = np.asarray(transform, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    if transform.shape == (3,):
        transform = se2_matrix(transform)
    if transform.shape[-2:] not in ((3, 3), (4, 4)):
        raise ValueError(f"transform must be a pose float[3] or [..., 3, 3] / [..., 4, 4] matrices, got shape {transform.shape}")
    n = transform.shape[-1] - 1
    if not np.allclose(transform[..., n, :], np.eye(n + 1)[n], atol=_RIGID_TOL):
        raise ValueError("transform: the bottom row of a homogeneous matrix must be (0, ..., 0, 1); pass poses through se2_matrix")
    if points.shape[-1:] != (n,):
        raise ValueError(f"a {n + 1}x{n + 1} transform acts on points float[..., {n}], got shape {points.shape}")
    return np.einsum("...ij,...j->...i", transform[..., :n, :n], points) + transform[..., :n, n]


def check_rigid(transform: np.ndarray, where: str = "transform") -> np.ndarray:
    """``transform`` as float64[4, 4] after checking it is a finite proper rigid motion.

    Raises ``ValueError`` naming ``where`` for a wrong shape, a non-finite entry, a bottom
    row other than ``(0, 0, 0, 1)`` or a rotation block that is not orthonormal with det +1.
    """
    m = np.asarray(transform, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"{where}: expected a 4x4 homogeneous matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError(f"{where}: matrix contains NaN or infinite values")
    if not np.allclose(m[3], (0.0, 0.0, 0.0, 1.0), atol=_RIGID_TOL):
        raise ValueError(f"{where}: bottom row must be (0, 0, 0, 1), got {m[3].tolist()}")
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=_RIGID_TOL) or np.linalg.det(r) < 0:
        raise ValueError(f"{where}: the 3x3 block is not a rotation (orthonormal, det +1)")
    return m


def is_planar(transform: np.ndarray) -> bool:
    """Whether a rigid 4x4 ``transform`` rotates about z only (any translation)."""
    r = np.asarray(transform, dtype=np.float64)[:3, :3]
    off = (r[2, 0], r[2, 1], r[0, 2], r[1, 2])
    return bool(max(abs(v) for v in off) <= _PLANAR_TOL and abs(r[2, 2] - 1.0) <= _PLANAR_TOL)


def anchor_transforms(world_from_ego: np.ndarray, anchor_index: int) -> np.ndarray:
    """Per-frame matrices float64[T, 4, 4] mapping anchor-frame points into frame ``k``'s ego frame.

    ``world_from_ego`` float[T, 4, 4] holds each frame's ego pose as the matrix mapping
    that ego frame into the world frame (see :func:`matrix_from_quaternion`);
    ``anchor_index`` (negative counts from the end) picks the anchor frame. Entry ``k`` is
    ``inv(world_from_ego[k]) @ world_from_ego[anchor]``: the transform
    :func:`warp_volume` needs to bring frame ``k``'s volume into the anchor frame.
    """
    w = np.asarray(world_from_ego, dtype=np.float64)
    if w.ndim != 3 or w.shape[1:] != (4, 4):
        raise ValueError(f"world_from_ego must be float[T, 4, 4], got shape {w.shape}")
    if not -w.shape[0] <= anchor_index < w.shape[0]:
        raise ValueError(f"anchor_index {anchor_index} is out of range for {w.shape[0]} frames")
    for k in range(w.shape[0]):
        check_rigid(w[k], f"world_from_ego[{k}]")
    return invert_transform(w) @ w[anchor_index]


def _check_fill(fill: object, dtype: np.dtype, where: str) -> None:
    value = np.asarray(fill)
    if value.ndim != 0:
        raise ValueError(f"{where}: fill must be a scalar, got shape {value.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        cast = value.astype(dtype)
    if not np.array_equal(cast, value, equal_nan=value.dtype.kind == "f" and cast.dtype.kind == "f"):
        raise ValueError(f"{where}: fill {fill!r} is not representable in the volume's dtype {dtype}")


def warp_volume(
    volume: np.ndarray,
    grid: GridSpec,
    transform: np.ndarray,
    fill: int | bool,
    out_grid: GridSpec | None = None,
    *,
    method: WarpMethod = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-label rigid warp ``O'(v') = O(T v')`` of one volume.

    ``volume`` [X, Y, Z] lies on ``grid`` (any dtype: uint8 semantics, bool masks, int32
    instance ids). ``transform`` float[4, 4] maps points (metres) of the output frame into
    the input volume's frame; the output lies on ``out_grid`` (``grid`` by default) in the
    output frame. Output voxel ``v'`` takes the label of the input voxel containing
    ``T`` applied to the centre of ``v'``; where that point lies outside ``grid`` it gets
    ``fill`` and ``valid`` is False.

    ``method``: ``"planar"`` (rotation about z only, any translation) looks up the source
    column once per output (x, y) column and gathers whole z columns; ``"general"`` does a
    full 3D nearest gather for any SE(3); ``"auto"`` picks planar when the transform allows.
    Both give identical results on matrices from :func:`pose_to_matrix`; for a transform
    planar only within the 1e-9 tolerance they can differ where a source point lies within
    about 1e-9 m of a voxel boundary.

    Returns ``(warped, valid)``: ``volume.dtype[X', Y', Z']`` and ``bool[X', Y', Z']``. To
    carry an input ``valid`` mask, warp it too with ``fill=False`` and AND the two.
    """
    grid.check_array(volume, "warp_volume volume")
    out_grid = grid if out_grid is None else out_grid
    m = check_rigid(transform, "warp_volume transform")
    _check_fill(fill, volume.dtype, "warp_volume")
    if method not in ("auto", "planar", "general"):
        raise ValueError(f"warp_volume: unknown method {method!r}; choose auto, planar or general")
    planar = is_planar(m)
    if method == "planar" and not planar:
        raise ValueError("warp_volume: method='planar' needs a rotation about z only")
    if method == "general" or not planar:
        return _warp_general(volume, grid, m, fill, out_grid)
    return _warp_planar(volume, grid, m, fill, out_grid)


def _warp_planar(volume: np.ndarray, grid: GridSpec, m: np.ndarray, fill: int | bool, out_grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    X, Y, Z = grid.shape
    cx, cy = out_grid.xy_centers()
    # Same operation order as _warp_general: with off-plane entries exactly 0 and 1 (as
    # pose_to_matrix makes them) both paths compute identical source coordinates.
    ix = grid.index_of(m[0, 0] * cx + m[0, 1] * cy + m[0, 3], 0)
    iy = grid.index_of(m[1, 0] * cx + m[1, 1] * cy + m[1, 3], 1)
    iz = grid.index_of(out_grid.centers(2) + m[2, 3], 2)
    valid_col = (ix >= 0) & (ix < X) & (iy >= 0) & (iy < Y)
    valid_z = (iz >= 0) & (iz < Z)
    columns = volume.reshape(X * Y, Z)[np.where(valid_col, ix * Y + iy, 0)]
    if not (iz.shape == (Z,) and np.array_equal(iz, np.arange(Z))):
        columns = columns[:, :, np.clip(iz, 0, Z - 1)]
    columns[~valid_col] = fill
    columns[:, :, ~valid_z] = fill
    return columns, valid_col[:, :, None] & valid_z[None, None, :]


def _warp_general(volume: np.ndarray, grid: GridSpec, m: np.ndarray, fill: int | bool, out_grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    X, Y, Z = grid.shape
    cx = out_grid.centers(0)[:, None, None]
    cy = out_grid.centers(1)[None, :, None]
    cz = out_grid.centers(2)[None, None, :]
    ix = grid.index_of(m[0, 0] * cx + m[0, 1] * cy + m[0, 2] * cz + m[0, 3], 0)
    iy = grid.index_of(m[1, 0] * cx + m[1, 1] * cy + m[1, 2] * cz + m[1, 3], 1)
    iz = grid.index_of(m[2, 0] * cx + m[2, 1] * cy + m[2, 2] * cz + m[2, 3], 2)
    valid = (ix >= 0) & (ix < X) & (iy >= 0) & (iy < Y) & (iz >= 0) & (iz < Z)
    warped = volume.reshape(-1)[np.where(valid, (ix * Y + iy) * Z + iz, 0)]
    warped[~valid] = fill
    return warped, valid


def warp_sequence(
    volumes: np.ndarray,
    grid: GridSpec,
    transforms: np.ndarray,
    fill: int | bool,
    out_grid: GridSpec | None = None,
    *,
    method: WarpMethod = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`warp_volume` per frame: ``volumes`` [T, X, Y, Z] with ``transforms`` float[T, 4, 4].

    Returns ``(warped [T, X', Y', Z'], valid bool[T, X', Y', Z'])``.
    """
    grid.check_array(volumes, "warp_sequence volumes", leading=1)
    transforms = np.asarray(transforms, dtype=np.float64)
    if transforms.shape != (volumes.shape[0], 4, 4):
        raise ValueError(f"warp_sequence: transforms must be float[{volumes.shape[0]}, 4, 4], got shape {transforms.shape}")
    pairs = [warp_volume(v, grid, t, fill, out_grid, method=method) for v, t in zip(volumes, transforms)]
    out_shape = (volumes.shape[0], *(grid if out_grid is None else out_grid).shape)
    warped = np.stack([p[0] for p in pairs]) if pairs else np.zeros(out_shape, dtype=volumes.dtype)
    valid = np.stack([p[1] for p in pairs]) if pairs else np.zeros(out_shape, dtype=bool)
    return warped, valid
