"""World models that learn nothing: the reference rows every learned model is shown beside.

All are *non-reactive*: the imagined world does not depend on the ego trajectory except through
the frame it is seen from, and the ego channel is stamped along each trajectory with
:func:`~adr1.occupancy.ego.stamp_ego` (on flat ground, ``FLAT_GROUND_TOP_Z``; at the origin
in the ego-centred convention). So a commanded collision shows up as ego voxels inside an
obstacle: they are impartial by construction. Future frame k is ``k * FRAME_DT`` seconds after
t; frames and conventions are those of :mod:`adr1.occupancy.frames`.

- :class:`CopyLastWorldModel` (``copy-last``): every future frame is the last history frame,
  unchanged, in the frame it is asked in. Ego-centred that is the literature's copy-and-paste
  with no motion compensation; in the anchor frame the static world is compensated for free.
- :class:`WarpLastWorldModel` (``warp-last``, ego-centred): the last history frame warped along
  the commanded motion into each commanded pose (the static world exactly compensated).
- :class:`ConstantVelocityWorldModel` (``constant-velocity``, anchor frame): dynamic agents move
  rigidly at velocities estimated on the history occupancy, everything else stays.
- :class:`OracleWorldModel` (``oracle``, anchor frame): the clip's true future world.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from adr1.data.clip import FRAME_DT, Clip
from adr1.data.store import DatasetStore
from adr1.occupancy.classes import DYNAMIC, FREE, class_mask
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec, stamp_ego
from adr1.occupancy.frames import ORIGIN, check_frame
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import pose_to_matrix, relative_pose, warp_volume
from adr1.world_model.protocol import History, Imagination, WorldModel, check_trajectories, register_world_model


def stamp_rollouts(grid: GridSpec, trajectories: np.ndarray, spec: EgoSpec = NAVSIM_EGO, frame: str = "anchor") -> np.ndarray:
    """The ego channel bool[G, F, X, Y, Z] of trajectories float[G, F, 3], on flat ground.

    Anchor frame: the body at each commanded pose; ego-centred: at the origin of every frame.
    """
    if check_frame(frame, "stamp_rollouts") == "ego":
        one = stamp_ego(grid, ORIGIN[None], spec)[0]
        return np.broadcast_to(one, (*trajectories.shape[:2], *grid.shape)).copy()
    return np.stack([stamp_ego(grid, poses, spec) for poses in trajectories])


def _rollouts(world: np.ndarray, trajectories: np.ndarray, grid: GridSpec, spec: EgoSpec, frame: str) -> Imagination:
    """An Imagination of the future world uint8[F, X, Y, Z] (or per rollout [G, F, X, Y, Z]) for every trajectory."""
    g = trajectories.shape[0]
    semantics = np.broadcast_to(world, (g, *world.shape[-4:])).copy()
    return Imagination(semantics=semantics, ego=stamp_rollouts(grid, trajectories, spec, frame))


def _checked(model: WorldModel, history: History, trajectories: np.ndarray) -> np.ndarray:
    """The trajectories as float64[G, F, 3], after checking the history is in the model's frame."""
    where = f"{model.name}: clip {history.clip_id!r}"
    if history.frame != model.frame:
        raise ValueError(
            f"{where}: the history is in the {history.frame} frame but this model imagines in the "
            f"{model.frame} frame (convert it with History.in_frame, or use imagine_in_frame)"
        )
    return check_trajectories(trajectories, where=f"{where}: trajectories")


class CopyLastWorldModel:
    """Every future frame is the last history frame's world, in the model's ``frame``; the ego follows each trajectory."""

    name = "copy-last"

    def __init__(self, ego_spec: EgoSpec = NAVSIM_EGO, frame: str = "anchor") -> None:
        self.ego_spec = ego_spec
        self.frame = check_frame(frame, self.name)

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The world at t repeated for F frames, for each of the G trajectories float[G, F, 3]."""
        traj = _checked(self, history, trajectories)
        world = np.broadcast_to(history.semantics[-1], (traj.shape[1], *history.grid.shape))
        return _rollouts(world, traj, history.grid, self.ego_spec, self.frame)


class WarpLastWorldModel:
    """Ego-centred: future frame k is the last history frame warped into the commanded pose k.

    ``O_k(v') = O_t(T v')`` with ``T`` the commanded pose k relative to the last history pose
    (nearest label; voxels the warp does not cover are free). The static world is compensated
    exactly for the commanded motion and nothing moves on its own.
    """

    name = "warp-last"
    frame = "ego"

    def __init__(self, ego_spec: EgoSpec = NAVSIM_EGO) -> None:
        self.ego_spec = ego_spec

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The warped last frame, F frames for each of the G trajectories float[G, F, 3]."""
        traj = _checked(self, history, trajectories)
        grid, last = history.grid, history.semantics[-1]
        local = relative_pose(history.ego_poses[-1].astype(np.float64), traj)  # [G, F, 3] in the ego frame of t
        matrices = pose_to_matrix(local[..., 0], local[..., 1], local[..., 2])
        world = np.stack([[warp_volume(last, grid, m, FREE)[0] for m in rollout] for rollout in matrices])
        return _rollouts(world, traj, grid, self.ego_spec, self.frame)


def occupancy_velocities(history: History, ids: np.ndarray) -> np.ndarray:
    """Velocity float64[N, 2] (m/s, the history's frame, anchor) of each instance in ``ids``, from the occupancy alone.

    The least-squares slope over the history frames of the instance's voxel centroid (x, y
    voxel centres, metres) against time; zero for an instance seen in one frame only. The agent
    table is not read.
    """
    grid = history.grid
    times = np.arange(history.num_frames) * FRAME_DT
    lookup = {int(i): n for n, i in enumerate(ids.tolist())}
    sums = np.zeros((history.num_frames, ids.size, 3))  # per frame and instance: Σx, Σy, count
    for k in range(history.num_frames):
        vox = np.argwhere(np.isin(history.instances[k], ids))
        if vox.size == 0:
            continue
        which = np.array([lookup[int(i)] for i in history.instances[k][vox[:, 0], vox[:, 1], vox[:, 2]]])
        centres = np.asarray(grid.range_min[:2]) + (vox[:, :2] + 0.5) * np.asarray(grid.voxel[:2])
        for c in range(2):
            sums[k, :, c] = np.bincount(which, centres[:, c], ids.size)
        sums[k, :, 2] = np.bincount(which, None, ids.size)
    out = np.zeros((ids.size, 2))
    for n in range(ids.size):
        seen = sums[:, n, 2] > 0
        if seen.sum() >= 2:
            t = times[seen] - times[seen].mean()
            centroid = sums[seen, n, :2] / sums[seen, n, 2:]
            out[n] = t @ (centroid - centroid.mean(axis=0)) / (t @ t)
    return out


class ConstantVelocityWorldModel:
    """Dynamic agents at t move rigidly at their estimated velocity; the rest of the world stays (anchor frame).

    Each dynamic instance (instance voxels of a dynamic class in the last history frame) is
    cut out of the scene (its voxels become free) and pasted back at every future frame k,
    shifted by ``velocity * k * FRAME_DT`` rounded to the nearest voxel in x and y (no turn,
    no vertical motion); voxels shifted off the grid are dropped, and pasted agents overwrite
    whatever is there. Velocities come from :func:`occupancy_velocities` (the history
    occupancy, not the agent table).
    """

    name = "constant-velocity"
    frame = "anchor"

    def __init__(self, ego_spec: EgoSpec = NAVSIM_EGO) -> None:
        self.ego_spec = ego_spec

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The constant-velocity future of F frames, for each of the G trajectories float[G, F, 3]."""
        traj = _checked(self, history, trajectories)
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
            velocity = occupancy_velocities(history, ids)
            steps = np.arange(1, frames + 1)[:, None, None] * FRAME_DT * velocity[None] / np.asarray(grid.voxel[:2])
            shifts = np.rint(steps).astype(np.int64)  # [F, N, 2] voxels
            bounds = np.append(starts, vox.shape[0])
            for n in range(ids.size):
                part, cls = vox[bounds[n] : bounds[n + 1]], classes[bounds[n] : bounds[n + 1]]
                for k in range(frames):
                    x, y = part[:, 0] + shifts[k, n, 0], part[:, 1] + shifts[k, n, 1]
                    keep = (x >= 0) & (x < grid.shape[0]) & (y >= 0) & (y < grid.shape[1])
                    world[k, x[keep], y[keep], part[keep, 2]] = cls[keep]
        return _rollouts(world, traj, grid, self.ego_spec, self.frame)


class OracleWorldModel:
    """The true future world of the clip (non-reactive); the ego follows each trajectory.

    ``source`` gives each clip's true future by clip id: a :class:`DatasetStore` (clips are
    loaded when asked for) or a mapping from id to :class:`Clip`. For a clip's own future
    trajectory its imagined world is the ground truth, so it scores 100 on G-IoU, f-IoU
    and DAF. It refuses a history that is not the start of the clip it holds.
    """

    name = "oracle"
    frame = "anchor"

    def __init__(self, source: DatasetStore | Mapping[str, Clip], ego_spec: EgoSpec = NAVSIM_EGO) -> None:
        self.source = source
        self.ego_spec = ego_spec

    @classmethod
    def from_data(cls, data: DatasetStore | None) -> OracleWorldModel:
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
        traj = _checked(self, history, trajectories)
        clip = self._clip(history.clip_id)
        clip.grid.require_same(history.grid, f"{where}: history grid")
        h = history.num_frames
        if (
            clip.history != h
            or not np.array_equal(clip.ego_poses[:h], history.ego_poses)
            or not np.array_equal(clip.semantics[h - 1], history.semantics[-1])
        ):
            raise ValueError(f"{where}: the history given is not the history of the stored clip of that id")
        if traj.shape[1] > clip.future:
            raise ValueError(f"{where}: asked for F = {traj.shape[1]} frames but the clip holds only {clip.future} future frames")
        return _rollouts(clip.semantics[h : h + traj.shape[1]], traj, history.grid, self.ego_spec, self.frame)


register_world_model(CopyLastWorldModel.name, lambda data, frame: CopyLastWorldModel(frame=frame))
register_world_model(WarpLastWorldModel.name, lambda data, frame: WarpLastWorldModel())
register_world_model(ConstantVelocityWorldModel.name, lambda data, frame: ConstantVelocityWorldModel())
register_world_model(OracleWorldModel.name, lambda data, frame: OracleWorldModel.from_data(data))
