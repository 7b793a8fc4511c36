"""World models: the protocol every one follows, and the non-learned baselines.

``imagine(history, trajectories[G, F, 3]) -> Imagination`` is what the Risk Foreseeing
Benchmark and the RL critic call (see :mod:`adr1.world_model.protocol`). Importing this
package registers the baselines ``copy-last``, ``constant-velocity`` and ``oracle`` for
:func:`world_model_by_name` / :func:`load_world_model`.
"""

from adr1.world_model.baselines import (
    ConstantVelocityWorldModel,
    CopyLastWorldModel,
    OracleWorldModel,
    agent_velocities,
    stamp_rollouts,
)
from adr1.world_model.protocol import (
    History,
    Imagination,
    WorldModel,
    check_imagination,
    check_trajectories,
    load_world_model,
    register_checkpoint_loader,
    register_world_model,
    world_model_by_name,
    world_model_names,
)

__all__ = [
    "ConstantVelocityWorldModel", "CopyLastWorldModel", "OracleWorldModel", "agent_velocities", "stamp_rollouts",
    "History", "Imagination", "WorldModel", "check_imagination", "check_trajectories", "load_world_model",
    "register_checkpoint_loader", "register_world_model", "world_model_by_name", "world_model_names",
]
