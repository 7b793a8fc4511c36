"""Three world models that learn nothing: the floor, a physics prior and the ceiling of RFB.

All three are *non-reactive*: the imagined world does not depend on the ego trajectory, only
the ego channel does, stamped along each trajectory with
:func:`~adr1.occupancy.ego.stamp_ego` (on flat ground, ``FLAT_GROUND_TOP_Z``). So a
commanded collision shows up as ego voxels inside an obstacle: they are impartial by
construction. Frames are the clip's anchor frame (metres, radians); future frame k is
``k * FRAME_DT`` seconds after t.

- :class:`CopyLastWorldModel` (``copy-last``): the world stays as it is at t.
- :class:`ConstantVelocityWorldModel` (``constant-velocity``): dynamic agents move rigidly at
  their last velocity, everything else stays.
- :class:`OracleWorldModel` (``oracle``): the clip's true future world.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from adr1.data.clip import FRAME_DT, Clip
from adr1.data.store import DatasetStore
from adr1.occupancy.classes import DYNAMIC, FREE, class_mask
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec, stamp_ego
from adr1.occupancy.grid import GridSpec
from adr1.world_model.protocol import History, Imagination, check_trajectories, register_world_model


def stamp_rollouts(grid: GridSpec, trajectories: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> np.ndarray:
    """The ego channel bool[G, F, X, Y, Z] of trajectories float[G, F, 3], on flat ground."""
    return np.stack([stamp_ego(grid, poses, spec) for poses in trajectories])


def _rollouts(world: np.ndarray, trajectories: np.ndarray, grid: GridSpec, spec: EgoSpec) -> Imagination:
    """An Imagination that repeats the future world uint8[F, X, Y, Z] for every trajectory."""
    g = trajectories.shape[0]
    semantics = np.broadcast_to(world, (g, *world.shape)).copy()
    return Imagination(semantics=semantics, ego=stamp_rollouts(grid, trajectories, spec))


class CopyLastWorldModel:
    """Every future frame is the last history frame's world; the ego follows each trajectory."""

    name = "copy-last"

    def __init__(self, ego_spec: EgoSpec = NAVSIM_EGO) -> None:
        self.ego_spec = ego_spec

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The world at t repeated for F frames, for each of the G trajectories float[G, F, 3]."""
        traj = check_trajectories(trajectories, where=f"{self.name}: trajectories for clip {history.clip_id!r}")
        world = np.broadcast_to(history.semantics[-1], (traj.shape[1], *history.grid.shape))
        return _rollouts(world, traj, history.grid, self.ego_spec)


def agent_velocities(history: History, ids: np.ndarray) -> np.ndarray:
    """Velocity float64[N, 2] (m/s, anchor frame) at t of each instance in ``ids``.

    From the history agent table's row at frame H-1 where there is one; otherwise the
    displacement of the instance's voxel centroid from frame H-2 to H-1 over ``FRAME_DT``;
    zero for an instance seen in only one frame.
    """
    grid, last = history.grid, history.num_frames - 1
    rows = history.agents.at_frame(last)
    table = {int(i): v for i, v in zip(rows.id, rows.velocity)}
    out = np.zeros((ids.size, 2))
    for n, ident in enumerate(ids.tolist()):
        if ident in table:
            out[n] = table[ident]
        elif last >= 1:
            now, before = (np.argwhere(history.instances[k] == ident)[:, :2] for k in (last, last - 1))
            if now.size and before.size:
                out[n] = (now.mean(axis=0) - before.mean(axis=0)) * np.asarray(grid.voxel[:2]) / FRAME_DT
    return out


class ConstantVelocityWorldModel:
    """Dynamic agents at t move rigidly at their last velocity; the rest of the world stays.

    Each dynamic instance (instance voxels of a dynamic class in the last history frame) is
    cut out of the scene (its voxels become free) and pasted back at every future frame k,
    shifted by ``velocity * k * FRAME_DT`` rounded to the nearest voxel in x and y (no turn,
    no vertical motion); voxels shifted off the grid are dropped, and pasted agents overwrite
    whatever is there. Velocities come from :func:`agent_velocities`.
    """

    name = "constant-velocity"

    def __init__(self, ego_spec: EgoSpec = NAVSIM_EGO) -> None:
        self.ego_spec = ego_spec

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The constant-velocity future of F frames, for each of the G trajectories float[G, F, 3]."""
        traj = check_trajectories(trajectories, where=f"{self.name}: trajectories for clip {history.clip_id!r}")
        grid, frames = history.grid, traj.shape[1]
        last, inst = history.semantics[-1], history.instances[-1]
        moving = (inst > 0) & class_mask(DYNAMIC)[last]
        world = np.broadcast_to(np.where(moving, np.uint8(FREE), last), (frames, *grid.shape)).copy()
        vox = np.argwhere(moving)
        if vox.size:
            ident = inst[moving]
            order = np.argsort(ident, kind="stable")
            vox, ident = vox[order], ident[order]
            classes = last[vox[:, 0], vox[:, 1], vox[:, 2]]
            ids, starts = np.unique(ident, return_index=True)
            velocity = agent_velocities(history, ids)
            steps = np.arange(1, frames + 1)[:, None, None] * FRAME_DT * velocity[None] / np.asarray(grid.voxel[:2])
            shifts = np.rint(steps).astype(np.int64)  # [F, N, 2] voxels
            bounds = np.append(starts, vox.shape[0])
            for n in range(ids.size):
                part, cls = vox[bounds[n]:bounds[n + 1]], classes[bounds[n]:bounds[n + 1]]
                for k in range(frames):
                    x, y = part[:, 0] + shifts[k, n, 0], part[:, 1] + shifts[k, n, 1]
                    keep = (x >= 0) & (x < grid.shape[0]) & (y >= 0) & (y < grid.shape[1])
                    world[k, x[keep], y[keep], part[keep, 2]] = cls[keep]
        return _rollouts(world, traj, grid, self.ego_spec)


class OracleWorldModel:
    """The true future world of the clip (non-reactive); the ego follows each trajectory.

    ``source`` gives each clip's true future by clip id: a :class:`DatasetStore` (clips are
    loaded when asked for) or a mapping from id to :class:`Clip`. For a clip's own future
    trajectory its imagined world is the ground truth, so it scores 100 on G-IoU, f-IoU
    and DAF. It refuses a history that is not the start of the clip it holds.
    """

    name = "oracle"

    def __init__(self, source: DatasetStore | Mapping[str, Clip], ego_spec: EgoSpec = NAVSIM_EGO) -> None:
        self.source = source
        self.ego_spec = ego_spec

    @classmethod
    def from_data(cls, data: DatasetStore | None) -> "OracleWorldModel":
        """The oracle of dataset ``data``; it needs one, since it answers with the data's truth."""
        if data is None:
            raise ValueError("the oracle world model answers with the true future: give it the dataset it is run on")
        return cls(data)

    def _clip(self, clip_id: str) -> Clip:
        if isinstance(self.source, DatasetStore):
            if not self.source.has(clip_id):
                raise ValueError(f"{self.name}: dataset {self.source.root} holds no clip {clip_id!r}, so there is no true future for it")
            return self.source.load_clip(clip_id)
        try:
            return self.source[clip_id]
        except KeyError:
            raise ValueError(f"{self.name}: no true future for clip {clip_id!r} (it holds {len(self.source)} clips)") from None

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The true future frames H .. H+F-1 of the clip, for each of the G trajectories float[G, F, 3]."""
        where = f"{self.name}: clip {history.clip_id!r}"
        traj = check_trajectories(trajectories, where=f"{where}: trajectories")
        clip = self._clip(history.clip_id)
        clip.grid.require_same(history.grid, f"{where}: history grid")
        h = history.num_frames
        if clip.history != h or not np.array_equal(clip.ego_poses[:h], history.ego_poses) \
                or not np.array_equal(clip.semantics[h - 1], history.semantics[-1]):
            raise ValueError(f"{where}: the history given is not the history of the stored clip of that id")
        if traj.shape[1] > clip.future:
            raise ValueError(f"{where}: asked for F = {traj.shape[1]} frames but the clip holds only {clip.future} future frames")
        return _rollouts(clip.semantics[h:h + traj.shape[1]], traj, history.grid, self.ego_spec)


register_world_model(CopyLastWorldModel.name, lambda data: CopyLastWorldModel())
register_world_model(ConstantVelocityWorldModel.name, lambda data: ConstantVelocityWorldModel())
register_world_model(OracleWorldModel.name, OracleWorldModel.from_data)
