"""The diffusion planners and their imitation pre-training.

Two kinds, one base (:class:`DiffusionPlanner`: stochastic chains, their log-probability for
GRPO, the deterministic plan, checkpoints):

* ``diffusion-drive`` (:mod:`.diffusion_drive`) — truncated diffusion from k-means anchors
  with an anchor-confidence head, after DiffusionDrive;
* ``dit-ddim`` (:mod:`.dit`) — an adaLN-zero DiT that predicts ε, DDIM from pure noise,
  after ReCogDrive's planner.

Shared pieces: :mod:`.encoder` (BEV tokens and the condition vector), :mod:`.layers`,
:mod:`.normalization` (metric poses ↔ normalised states), :mod:`.scheduler` (DDIM),
:mod:`.chains`, :mod:`.anchors`, :mod:`.config`; training in :mod:`.train` on the data of
:mod:`.data`. See docs/diffusion_planners.md.
"""

from adr1.planning.diffusion.base import DiffusionPlanner, Exploration
from adr1.planning.diffusion.chains import Chains
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig, DiffusionDrivePlanner
from adr1.planning.diffusion.dit import DiTConfig, DiTPlanner
from adr1.planning.diffusion.scheduler import DDIMScheduler
from adr1.planning.diffusion.train import train_diffusion_drive, train_diffusion_planner, train_dit_ddim

__all__ = [
    "DiffusionPlanner",
    "Exploration",
    "Chains",
    "DiffusionConfig",
    "DiffusionDriveConfig",
    "DiffusionDrivePlanner",
    "DiTConfig",
    "DiTPlanner",
    "DDIMScheduler",
    "train_diffusion_drive",
    "train_diffusion_planner",
    "train_dit_ddim",
]
