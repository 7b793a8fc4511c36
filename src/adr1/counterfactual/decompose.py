"""Step 1 of Counterfactual Synthesis: split a clip's current frame into static world, agents and ego.

The decomposition comes from annotations where a clip has them: procedural clips carry an
agent table and instance ids, so the dynamic agents are the table's rows of the current
frame, the static environment is the current frame's semantics with every dynamic-class
voxel cleared, and the ego is its logged pose and speed. A clip that has dynamic-class
voxels but no agent rows (an imported Occ3D clip) is decomposed with
``adr1.occupancy.instances.decompose_instances`` (the Occ3D importer's clustering of
dynamic voxels into tracked instances).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.counterfactual.kinematics import EgoState
from adr1.data.clip import FRAME_DT, AgentTable, Clip
from adr1.occupancy.classes import DYNAMIC, FREE, class_mask
from adr1.occupancy.instances import decompose_instances
from adr1.occupancy.warp import wrap_angle

DYNAMIC_TABLE = class_mask(DYNAMIC)


@dataclass
class SceneDecomposition:
    """The current frame (index ``history - 1``) of a clip, in its anchor frame.

    ``static`` uint8[X, Y, Z]: the world with every dynamic-class voxel set to free;
    ``agents``: the dynamic agents' rows of the current frame (box centre, size, yaw and
    velocity in m, rad, m/s); ``instances`` int32[X, Y, Z]: their voxels (0 = none);
    ``ego``: the ego's state; ``origin``: ``"annotations"`` or ``"occ3d_instances"``.
    """

    static: np.ndarray
    agents: AgentTable
    instances: np.ndarray
    ego: EgoState
    origin: str


def ego_state(clip: Clip) -> EgoState:
    """The ego at the current frame: pose, logged speed, and the yaw rate of the last history step."""
    t = clip.history - 1
    x, y, yaw = (float(v) for v in clip.ego_poses[t])
    rate = float(wrap_angle(float(clip.ego_poses[t, 2]) - float(clip.ego_poses[t - 1, 2]))) / FRAME_DT if t >= 1 else 0.0
    return EgoState(x=x, y=y, yaw=yaw, speed=max(float(clip.ego_speed[t]), 0.0), yaw_rate=rate)


def _instances_from_voxels(clip: Clip) -> tuple[np.ndarray, AgentTable]:
    """Instances and agent table of a clip without annotations, from the Occ3D importer's decomposition."""
    instances, agents = decompose_instances(clip.semantics, clip.grid, frame_dt=FRAME_DT)
    return np.asarray(instances, dtype=np.int32), agents


def decompose(clip: Clip) -> SceneDecomposition:
    """Static environment, dynamic agents and ego of ``clip``'s current frame."""
    t = clip.history - 1
    current = clip.semantics[t]
    dynamic_voxels = DYNAMIC_TABLE[current]
    agents, instances, origin = clip.agents, clip.instances[t], "annotations"
    if dynamic_voxels.any() and len(agents.at_frame(t)) == 0:
        all_instances, agents = _instances_from_voxels(clip)
        instances, origin = all_instances[t], "occ3d_instances"
    rows = agents.at_frame(t)
    rows = rows.select(DYNAMIC_TABLE[rows.cls])
    static = np.where(dynamic_voxels, np.uint8(FREE), current)
    return SceneDecomposition(static=static, agents=rows, instances=instances, ego=ego_state(clip), origin=origin)
