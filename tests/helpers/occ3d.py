"""Small Occ3D roots built from the real frame: a static world seen from ego poses that move in whole voxels.

The poses move in whole voxels and turn in right angles, so the warp maps voxel centres onto voxel
centres and every imported frame must equal the anchor frame wherever it is valid. ``sample`` is the
real ``labels.npz`` (the ``occ3d_sample`` fixture).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from adr1.data import AgentTable, Clip
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import Occ3DScene, chain_samples, synthetic_token, write_annotations, write_labels, yaw_quaternion
from adr1.occupancy import FREE, OCC3D, TINY, pose_to_matrix, stamp_ego, warp_volume

T0_US = 1_533_151_603_547_590
"""The first keyframe's timestamp (µs); keyframes follow every 0.5 s."""


def static_world_clip(clip_id: str, world: np.ndarray, poses: np.ndarray, speed: float, command: str) -> Clip:
    """A fully valid TINY clip of 10 frames: the static anchor-frame ``world`` uint8[X, Y, Z], the ego at ``poses``
    float32[10, 3] driving ``speed`` m/s, its route its own path."""
    return Clip(
        id=clip_id,
        grid=TINY,
        semantics=np.broadcast_to(world, (10, *TINY.shape)).copy(),
        ego=stamp_ego(TINY, poses),
        valid=np.ones((10, *TINY.shape), bool),
        instances=np.zeros((10, *TINY.shape), np.int32),
        ego_poses=poses,
        ego_speed=np.full(10, speed, np.float32),
        ego_accel=np.zeros(10, np.float32),
        command=command,
        agents=AgentTable.empty(),
        speed_limit=10.0,
        route=poses[:, :2].copy(),
        source="hand",
    )


def straight_poses(n: int, anchor: int = 3, step: float = 1.2) -> list[tuple[float, float, float]]:
    """Ego poses (x, y, yaw) in the world frame moving ``step`` metres along +x per keyframe, at the origin at ``anchor``."""
    return [(step * (k - anchor), 0.0, 0.0) for k in range(n)]


def static_scene(
    root: Path, name: str, poses: Sequence[tuple[float, float, float]], sample: Path, split: str | None = "train"
) -> Occ3DScene:
    """Write the labels of scene ``name``: the real frame as a static world, seen from each ego pose (world frame)."""
    world = load_occ3d_labels(sample)
    tokens = [synthetic_token(name, k) for k in range(len(poses))]
    for token, (x, y, yaw) in zip(tokens, poses):
        ego_to_world = pose_to_matrix(x, y, yaw)
        semantics, lidar, camera = (warp_volume(v, OCC3D, ego_to_world, fill)[0] for v, fill in zip(world, (FREE, False, False)))
        write_labels(root / "gts" / name / token / "labels.npz", semantics, lidar, camera)
    stamps = [T0_US + 500_000 * k for k in range(len(poses))]
    return Occ3DScene(name, split, chain_samples(name, tokens, stamps, [((x, y, 0.0), yaw_quaternion(yaw)) for x, y, yaw in poses]))


def occ3d_root(root: Path, scenes: dict[str, tuple[Sequence[tuple[float, float, float]], str | None]], sample: Path) -> Path:
    """An Occ3D root holding the given static scenes (name -> (poses, split)) and their annotations.json."""
    write_annotations(root, [static_scene(root, name, poses, sample, split) for name, (poses, split) in scenes.items()])
    return root
