"""A run of consecutive clip frames in either frame convention: anchor (stored) or per-frame ego-centred.

See :mod:`adr1.occupancy.frames` for the conventions. A :class:`FrameWindow` holds frames
``start .. start + n - 1`` of a clip: the volumes, the agent rows of those frames and ``poses``
float64[n, 3], each frame's ego pose in the anchor frame. ``poses`` are the same in both
conventions (they are what relates the frames); everything else is in ``frame``:

- ``"anchor"``: volumes, agent boxes and velocities in the anchor frame, as stored;
- ``"ego"``: frame k's volumes, agent boxes (centre, yaw) and velocities (ground-relative,
  in ego-k axes) in the ego frame at ``poses[k]``, the ego channel at the origin.

Converting to ``"ego"`` warps semantics (fill free), instances (fill 0) and the valid mask
(fill False), ANDs coverage into ``valid`` and re-stamps the ego at the origin
(:func:`~adr1.occupancy.frames.ego_at_origin`); converting back warps every volume, the ego
channel included (an ego-centred window may hold an imagined ego, which is kept as imagined).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from adr1.data.clip import AgentTable, Clip
from adr1.occupancy.classes import FREE
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.frames import (
    check_frame,
    ego_at_origin,
    poses_in_ego_frame,
    rotate_to_ego_frame,
    to_anchor_frame,
    to_ego_frames,
)
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import compose_poses


def agents_in_frame(agents: AgentTable, poses: np.ndarray, start: int, src: str, dst: str) -> AgentTable:
    """Agent rows of frames ``start .. start + len(poses) - 1`` moved from convention ``src`` into ``dst``.

    Row r of frame f is moved with pose ``poses[f - start]``: centre (x, y) and yaw by the rigid
    motion, velocity rotated; z and size unchanged. A row of a frame outside the window is an error.
    """
    if src == dst or len(agents) == 0:
        return agents
    offset = agents.frame.astype(np.int64) - start
    if (offset < 0).any() or (offset >= len(poses)).any():
        raise ValueError(
            f"agent rows of frames {sorted(set(agents.frame.tolist()))} lie outside the window {start}..{start + len(poses) - 1}"
        )
    frame_pose = np.asarray(poses, dtype=np.float64)[offset]
    box = np.column_stack([agents.center[:, 0], agents.center[:, 1], agents.yaw]).astype(np.float64)
    if dst == "ego":
        moved, yaw = poses_in_ego_frame(box, frame_pose), frame_pose[:, 2]
        velocity = rotate_to_ego_frame(agents.velocity, yaw)
    else:
        moved = compose_poses(frame_pose, box)
        velocity = rotate_to_ego_frame(agents.velocity, -frame_pose[:, 2])
    center = agents.center.copy()
    center[:, :2] = moved[:, :2]
    return replace(
        agents,
        center=center.astype(agents.center.dtype),
        yaw=moved[:, 2].astype(agents.yaw.dtype),
        velocity=velocity.astype(agents.velocity.dtype),
    )


@dataclass(frozen=True, eq=False)
class FrameWindow:
    """Frames ``start .. start + n - 1`` of a clip in convention ``frame`` (see the module docstring).

    ``semantics`` uint8, ``ego`` / ``valid`` bool, ``instances`` int32, all [n, X, Y, Z] on
    ``grid``; ``agents`` the rows of those frames (``frame`` = clip frame index); ``poses``
    float64[n, 3] the anchor-frame ego pose of each frame.
    """

    grid: GridSpec
    frame: str
    start: int
    poses: np.ndarray
    semantics: np.ndarray
    ego: np.ndarray
    valid: np.ndarray
    instances: np.ndarray
    agents: AgentTable

    @classmethod
    def of_clip(cls, clip: Clip, start: int, stop: int, poses: np.ndarray | None = None) -> FrameWindow:
        """Clip frames ``start .. stop - 1`` in the anchor frame (views of the clip's arrays).

        ``poses`` (default the clip's ``ego_poses[start:stop]``) are the ego poses the window's
        frames would be seen from ego-centred.
        """
        if not 0 <= start < stop <= clip.num_frames:
            raise ValueError(f"clip {clip.id!r}: frames {start}..{stop - 1} are not inside 0..{clip.num_frames - 1}")
        p = clip.ego_poses[start:stop] if poses is None else poses
        rows = clip.agents.select((clip.agents.frame >= start) & (clip.agents.frame < stop))
        return cls(
            clip.grid,
            "anchor",
            start,
            np.asarray(p, dtype=np.float64),
            clip.semantics[start:stop],
            clip.ego[start:stop],
            clip.valid[start:stop],
            clip.instances[start:stop],
            rows,
        )

    @property
    def num_frames(self) -> int:
        """n."""
        return int(self.semantics.shape[0])

    def in_frame(self, frame: str, spec: EgoSpec = NAVSIM_EGO) -> FrameWindow:
        """This window in convention ``frame`` (itself if it is already in it)."""
        dst = check_frame(frame, "FrameWindow.in_frame")
        if dst == self.frame:
            return self
        g, p = self.grid, self.poses
        warp = to_ego_frames if dst == "ego" else to_anchor_frame
        semantics, covered = warp(self.semantics, g, p, FREE)
        instances, _ = warp(self.instances, g, p, 0)
        valid, _ = warp(self.valid, g, p, False)
        ego = ego_at_origin(g, self.ego, spec) if dst == "ego" else warp(self.ego, g, p, False)[0]
        agents = agents_in_frame(self.agents, p, self.start, self.frame, dst)
        return replace(self, frame=dst, semantics=semantics, ego=ego, valid=valid & covered, instances=instances, agents=agents)
