"""World models: the protocol every one follows, the non-learned baselines and the Impartial World Model.

``imagine(history, trajectories[G, F, 3]) -> Imagination`` is what the Risk Foreseeing
Benchmark and the RL critic call (see :mod:`adr1.world_model.protocol`). Importing this
package registers the reference models ``copy-last``, ``warp-last``, ``constant-velocity`` and ``oracle`` for
:func:`world_model_by_name` / :func:`load_world_model`, and a checkpoint loader that makes
any ``adr1 train-world-model`` output folder loadable by path (torch is imported only then).
"""

from pathlib import Path

from adr1.world_model.baselines import (
    ConstantVelocityWorldModel,
    CopyLastWorldModel,
    OracleWorldModel,
    WarpLastWorldModel,
    occupancy_velocities,
    stamp_rollouts,
)
from adr1.world_model.frames import imagination_in_frame, imagine_in_frame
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


def _load_iwm_checkpoint(path: Path) -> "WorldModel | None":
    # Imported here: it loads torch, and `import adr1.world_model` (the CLI's parsers) stays without torch.
    from adr1.world_model.checkpoint import checkpoint_loader

    return checkpoint_loader(path)


register_checkpoint_loader(_load_iwm_checkpoint)

__all__ = [
    "ConstantVelocityWorldModel",
    "CopyLastWorldModel",
    "OracleWorldModel",
    "WarpLastWorldModel",
    "occupancy_velocities",
    "stamp_rollouts",
    "imagination_in_frame",
    "imagine_in_frame",
    "History",
    "Imagination",
    "WorldModel",
    "check_imagination",
    "check_trajectories",
    "load_world_model",
    "register_checkpoint_loader",
    "register_world_model",
    "world_model_by_name",
    "world_model_names",
]
