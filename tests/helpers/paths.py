"""Where the read-only reference data lies: ``../shared`` beside the project, or ``$ADR1_SHARED`` (for a worktree elsewhere)."""

from __future__ import annotations

import os
from pathlib import Path

SHARED = Path(os.environ.get("ADR1_SHARED") or Path(__file__).resolve().parents[2].parent / "shared")
"""The reference folder (real Occ3D frame, NAVSIM anchors); never written, never copied into the project."""
SHARED_DATA = SHARED / "data"
OCC3D_SAMPLE = SHARED_DATA / "occ3d-nuscenes-sample" / "29796060110c4163b07f06eff4af0753" / "labels.npz"
"""One real Occ3D-nuScenes ground-truth frame (``semantics``, ``mask_lidar``, ``mask_camera``; 200 x 200 x 16)."""
NAVSIM_ANCHORS = SHARED_DATA / "navsim-anchors" / "kmeans_navsim_traj_20.npy"
