"""The motion-compensated last frame: what a forecaster predicts changes from.

Given the past of a clip and G commanded trajectories (anchor-frame rear-axle poses at future
frames 1..F), the prior of future frame k is the last history frame (t) moved by nothing but the
commanded motion, in the model's frame convention (:mod:`adr1.occupancy.frames`):

- ``"ego"``: the last frame warped into the ego frame at the commanded pose k,
  ``O_k(v') = O_t(T_k v')`` (the paper's synthesis equation; nearest label, uncovered voxels
  free), the ego at the origin: the ``warp-last`` reference row;
- ``"anchor"``: the last frame as it is (the static world needs no compensation there), the
  ego re-stamped at the commanded pose k: the anchor-frame ``copy-last`` row.

Either way the prior is exact for a static, non-reactive world; what it gets wrong is what moves
on its own (agents) and what comes into view. A forecaster with a prior
(:attr:`~adr1.world_model.presets.ForecasterConfig.prior`) learns those changes.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.frames import check_frame
from adr1.world_model.baselines import CopyLastWorldModel, WarpLastWorldModel
from adr1.world_model.protocol import History, Imagination, WorldModel


def prior_model(frame: str, spec: EgoSpec = NAVSIM_EGO) -> WorldModel:
    """The reference model whose imagination is the prior in convention ``frame``."""
    if check_frame(frame, "prior frame") == "ego":
        return WarpLastWorldModel(spec)
    return CopyLastWorldModel(spec, frame="anchor")


def motion_compensated_last(history: History, trajectories: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> Imagination:
    """The prior of every future frame of G trajectories float[G, F, 3], in ``history.frame`` (module docstring).

    ``semantics`` uint8[G, F, X, Y, Z] and ``ego`` bool[G, F, X, Y, Z].
    """
    return prior_model(history.frame, spec).imagine(history, trajectories)
