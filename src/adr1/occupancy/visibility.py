"""A sensor model for our occupancy frames: what the ego's lidar and cameras can see.

The procedural world knows every voxel; a real Occ3D-nuScenes frame does not, and says so
with two masks (``mask_lidar``, ``mask_camera``). This module computes those masks for our
frames from sight lines through the occupancy (:func:`adr1.occupancy.sightlines.sight_lines`),
after Occ3D's rule: a voxel is lidar-visible if a lidar beam passes through it on its way
to, or ends in, the first occupied voxel it meets; camera-visible if it lies in some
camera's frustum with nothing occupied between it and the camera, and is lidar-visible (in
the real frame every camera-visible voxel is lidar-visible: Occ3D's camera rays walk the
lidar-built occupancy). One set of sight lines per frame serves both
(:func:`frame_view`).

The rig is nuScenes' (``NUSCENES_RIG``; mounts and headings from nuScenes' calibrated_sensor
records, in the ego frame: x forward from the rear axle, y left, z up):

- ``LIDAR_TOP``, a Velodyne HDL-32E at (0.94, 0.00) m, 1.84 m up: 32 beams evenly spaced
  from -30.67 to +10.67 deg elevation. A voxel is on a beam when one of the 32 elevations
  falls inside the voxel's elevation extent seen from the sensor; in azimuth every voxel is
  on a beam (1084 azimuths a turn, 0.33 deg, finer than a voxel's width at the grid's far
  corner). A beam that meets nothing inside the grid leaves no trace (no echo: Occ3D casts
  rays only to lidar points).
- Six cameras about 1.5 m up (front, front-left/right at +-55 deg, back-left/right at
  +-110 deg: 64.6 x 39.1 deg fields of view; back: 89.3 x 58.2 deg), seeing every voxel
  whose centre is in a frustum and in sight: the dense limit of Occ3D's one ray per pixel
  (1600 x 900 pixels a camera, 0.05 deg apart).

Approximations (their effect on coverage: ``docs/realism.md``): sensor heights are taken above the
ground under the ego (the pose is the rear-axle centre on the ground), the ground's height
read from the ego channel (flat unless the ego stands on a ramp or a curb); camera pitch
(under 1 deg in nuScenes) and roll are ignored and each frustum is symmetric about its axis;
the cameras' sight lines start at the lidar, 0.3 m above the cameras' mean mount (each
frustum from its own mount); the ego body does not occlude (Occ3D's semantics hold no ego either).
Occ3D aggregates the lidar sweeps of 21 keyframes around each frame, with moving objects
re-aligned to the frame; here each frame's own sweep is cast through its own occupancy and,
with ``lidar_poses="clip"``, a frame's lidar mask is the union of the sweeps of every frame
of its clip (what the sensor observed of each place during the clip).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from adr1.occupancy.boxes import surface_level
from adr1.occupancy.classes import FREE
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.sightlines import SightLines, sight_lines

LIDAR_POSES = ("clip", "frame")
"""Whose sweeps make a frame's lidar mask: those of every frame of its clip, or its own only."""


@dataclass(frozen=True)
class Lidar:
    """A spinning lidar: mount (m, ego frame; ``z`` above the ground) and its beams' elevations (deg, evenly spaced)."""

    x: float = 0.944
    y: float = 0.0
    z: float = 1.840
    min_elevation_deg: float = -30.67
    max_elevation_deg: float = 10.67
    beams: int = 32

    def beam_slopes(self) -> np.ndarray:
        """float[beams]: tan(elevation) of each beam, ascending."""
        return np.tan(np.radians(np.linspace(self.min_elevation_deg, self.max_elevation_deg, self.beams)))


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: mount (m, ego frame; ``z`` above the ground), heading (deg, from +x) and fields of view (deg)."""

    name: str
    x: float
    y: float
    z: float
    yaw_deg: float
    hfov_deg: float
    vfov_deg: float


NUSCENES_CAMERAS: tuple[Camera, ...] = (
    Camera("CAM_FRONT", 1.701, 0.016, 1.511, 0.3, 64.6, 39.1),
    Camera("CAM_FRONT_LEFT", 1.524, 0.495, 1.509, 55.2, 64.3, 38.9),
    Camera("CAM_FRONT_RIGHT", 1.551, -0.493, 1.496, -56.4, 64.8, 39.3),
    Camera("CAM_BACK_LEFT", 1.036, 0.485, 1.591, 108.6, 65.0, 39.4),
    Camera("CAM_BACK_RIGHT", 1.015, -0.481, 1.562, -110.8, 64.8, 39.3),
    Camera("CAM_BACK", 0.028, 0.003, 1.579, 179.9, 89.3, 58.2),
)
"""nuScenes' six cameras (v1.0 calibrated_sensor: translation, yaw of the optical axis, fields of view of the 1600 x 900 intrinsics)."""


@dataclass(frozen=True)
class SensorRig:
    """The ego's sensors.

    ``lidar_poses``: see :data:`LIDAR_POSES`; ``camera_within_lidar``: camera-visible implies
    lidar-visible, as in Occ3D.
    """

    lidar: Lidar = field(default_factory=Lidar)
    cameras: tuple[Camera, ...] = NUSCENES_CAMERAS
    lidar_poses: str = "clip"
    camera_within_lidar: bool = True

    def __post_init__(self) -> None:
        if self.lidar_poses not in LIDAR_POSES:
            raise ValueError(f"SensorRig.lidar_poses must be one of {LIDAR_POSES}, got {self.lidar_poses!r}")


NUSCENES_RIG = SensorRig()


def _mount(pose: np.ndarray, ground_z: float, x: float, y: float, z: float) -> np.ndarray:
    """A sensor mount ``(x, y)`` in the ego frame, ``z`` above the ground, placed at ``pose`` (x, y, yaw) on ground ``ground_z``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * x - s * y, pose[1] + s * x + c * y, ground_z + z])


def _offsets(grid: GridSpec, point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel-centre offsets from ``point`` along x, y, z, shaped to broadcast to [X, Y, Z]."""
    return (
        (grid.centers(0) - point[0])[:, None, None],
        (grid.centers(1) - point[1])[None, :, None],
        (grid.centers(2) - point[2])[None, None, :],
    )


def _slopes(dz_lo: np.ndarray, dz_hi: np.ndarray, r_min: np.ndarray, r_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least and greatest tan(elevation) over a patch at heights ``[dz_lo, dz_hi]`` and horizontal distances ``[r_min, r_max]``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        top = np.where(dz_hi > 0, dz_hi / r_min, dz_hi / r_max)
        bottom = np.where(dz_lo > 0, dz_lo / r_max, dz_lo / r_min)
    return bottom, top


def on_a_beam(grid: GridSpec, origin: np.ndarray, lidar: Lidar, lines: SightLines) -> np.ndarray:
    """bool[X, Y, Z]: voxels in sight of ``origin`` (m) a beam of ``lidar`` passes through, its ray ending on something.

    A beam passes through a voxel when its elevation lies in the elevation extent, seen from
    the sensor, of the voxel (when its centre is in sight) or of one of its lit faces (a
    far road voxel shows only its top face: the beams that would cross its sides hit the
    road voxels before it).
    """
    candidate = lines.seen & lines.returns
    ix, iy, iz = np.nonzero(candidate)
    voxel = np.array(grid.voxel)
    lo = np.array(grid.range_min) + np.stack([ix, iy, iz], axis=1) * voxel - origin
    hi = lo + voxel
    near = np.where(lo > 0, lo, np.where(hi < 0, -hi, 0.0))  # per-axis gap from the origin to the voxel's extent
    far = np.maximum(np.abs(lo), np.abs(hi))
    slopes = lidar.beam_slopes()

    def crossed(dz_lo: np.ndarray, dz_hi: np.ndarray, r_min: np.ndarray, r_max: np.ndarray) -> np.ndarray:
        bottom, top = _slopes(dz_lo, dz_hi, r_min, r_max)
        return np.searchsorted(slopes, bottom, side="left") < np.searchsorted(slopes, top, side="right")

    foot_min, foot_max = np.hypot(near[:, 0], near[:, 1]), np.hypot(far[:, 0], far[:, 1])
    hit = lines.clear[ix, iy, iz] & crossed(lo[:, 2], hi[:, 2], foot_min, foot_max)
    face_z = np.where(lo[:, 2] > 0, lo[:, 2], hi[:, 2])  # the horizontal face on the sensor's side
    hit |= lines.lit_faces[2, ix, iy, iz] & crossed(face_z, face_z, foot_min, foot_max)
    for axis, other in ((0, 1), (1, 0)):
        gap = np.where(lo[:, axis] > 0, lo[:, axis], -hi[:, axis])  # distance to the vertical face on the sensor's side
        face_min, face_max = np.hypot(gap, near[:, other]), np.hypot(gap, far[:, other])
        hit |= lines.lit_faces[axis, ix, iy, iz] & crossed(lo[:, 2], hi[:, 2], face_min, face_max)
    out = np.zeros(grid.shape, dtype=bool)
    out[ix[hit], iy[hit], iz[hit]] = True
    return out


def in_a_frustum(grid: GridSpec, pose: np.ndarray, ground_z: float, cameras: tuple[Camera, ...]) -> np.ndarray:
    """bool[X, Y, Z]: voxels whose centre lies inside the frustum of at least one camera of the ego at ``pose``."""
    inside = np.zeros(grid.shape, dtype=bool)
    for camera in cameras:
        dx, dy, dz = _offsets(grid, _mount(pose, ground_z, camera.x, camera.y, camera.z))
        yaw = pose[2] + math.radians(camera.yaw_deg)
        forward = math.cos(yaw) * dx + math.sin(yaw) * dy
        left = -math.sin(yaw) * dx + math.cos(yaw) * dy
        half_w, half_h = math.tan(math.radians(camera.hfov_deg) / 2), math.tan(math.radians(camera.vfov_deg) / 2)
        inside |= (forward > 0) & (np.abs(left) <= half_w * forward) & (np.abs(dz) <= half_h * forward)
    return inside


def frame_view(occupied: np.ndarray, grid: GridSpec, pose: np.ndarray, ground_z: float, rig: SensorRig) -> tuple[np.ndarray, np.ndarray]:
    """``(sweep, camera)`` bool[X, Y, Z]: one lidar sweep and the cameras' view from the ego at ``pose`` on ground ``ground_z``.

    ``sweep``: the voxels the lidar's beams pass through up to and including the first
    occupied one, for beams that end on something (a voxel on a beam, in sight of the
    sensor, its ray ending inside the grid; the voxel holding the sensor always counts).
    ``camera``: the voxels inside some camera's frustum and in sight of the lidar, which
    stands for the cameras (0.3 m above their mean mount).
    """
    lidar = rig.lidar
    origin = _mount(pose, ground_z, lidar.x, lidar.y, lidar.z)
    lines = sight_lines(occupied, grid, origin)
    sweep = on_a_beam(grid, origin, lidar, lines)
    index = tuple(int(i) for i in np.floor((origin - np.array(grid.range_min)) / np.array(grid.voxel)))
    if all(0 <= i < s for i, s in zip(index, grid.shape)):
        sweep[index] = True
    return sweep, lines.seen & in_a_frustum(grid, pose, ground_z, rig.cameras)


def ground_heights(ego: np.ndarray, grid: GridSpec) -> np.ndarray:
    """float[T]: the ground's top (m) under the ego at each frame of an ego channel bool[T, X, Y, Z].

    Flat ground (:data:`~adr1.occupancy.ego.FLAT_GROUND_TOP_Z`) raised by as many levels as
    the body's lowest voxel stands above where it stands on flat ground; flat where the
    channel is empty (the ego off the grid).
    """
    flat_bottom = int(surface_level(grid, FLAT_GROUND_TOP_Z)) + 1
    levels = np.any(np.asarray(ego, dtype=bool), axis=(1, 2))
    lowest = np.where(np.any(levels, axis=1), np.argmax(levels, axis=1), flat_bottom)
    return FLAT_GROUND_TOP_Z + (lowest - flat_bottom) * grid.voxel[2]


def clip_visibility(
    semantics: np.ndarray, ego: np.ndarray, ego_poses: np.ndarray, grid: GridSpec, rig: SensorRig = NUSCENES_RIG
) -> tuple[np.ndarray, np.ndarray]:
    """``(lidar, camera)`` bool[T, X, Y, Z]: the rig's view of every frame of a clip, in the clip's own frame.

    ``semantics`` uint8[T, X, Y, Z] (occupied = any class but free) and ``ego``
    bool[T, X, Y, Z] on ``grid``, ``ego_poses`` float[T, 3] (x, y, yaw; m, rad) in the same
    frame: frame ``k`` is seen by the sensors on the ego at pose ``k`` (its lidar mask is the
    union of every frame's sweep with ``rig.lidar_poses == "clip"``).
    """
    semantics = np.asarray(semantics)
    poses = np.asarray(ego_poses, dtype=np.float64)
    shapes_fit = semantics.ndim == 4 and tuple(semantics.shape[1:]) == grid.shape and np.shape(ego) == semantics.shape
    if not shapes_fit or poses.shape != (len(semantics), 3):
        raise ValueError(
            f"clip_visibility: semantics {semantics.shape}, ego {np.shape(ego)} and ego_poses {poses.shape} must be"
            f" [T, {', '.join(map(str, grid.shape))}] twice and [T, 3]"
        )
    grounds = ground_heights(ego, grid)
    occupied = semantics != FREE
    views = [frame_view(occupied[k], grid, poses[k], float(grounds[k]), rig) for k in range(len(poses))]
    lidar = np.stack([sweep for sweep, _ in views])
    camera = np.stack([view for _, view in views])
    if rig.lidar_poses == "clip":
        lidar[:] = lidar.any(axis=0)
    if rig.camera_within_lidar:
        camera &= lidar
    return lidar, camera
