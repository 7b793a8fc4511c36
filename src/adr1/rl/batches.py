"""Which train scenarios a GRPO step sees, and the seeds of its random draws.

Everything random in a step is a function of ``(seed, step)`` alone: the scenario order is
an epoch-wise permutation seeded by ``(seed, epoch)``, and each observation's chains are
drawn from a generator seeded by ``(seed, step, position in the batch, stream)``. So a
resumed run repeats an uninterrupted one exactly, and a step's samples do not depend on how
the batch is split over ranks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from adr1.data.kinds import no_scenarios_message
from adr1.data.store import DatasetStore
from adr1.planning.curation import CURATION_FILE, read_curation, stale_reason
from adr1.planning.interface import PlannerInput
from adr1.planning.reference import ProgressReferences
from adr1.planning.scene import PDMScene
from adr1.train.batches import EpochBatches
from adr1.world_model.protocol import History

POLICY_STREAM = 0
"""Stream of the chains sampled from the policy being refined."""
BC_STREAM = 1
"""Stream of the BC term: chains of the frozen reference, or the noise of the expert-denoising loss."""
SHUFFLE_STREAM = 2
"""Stream of the null control's permutation of the step's advantages (index 0: one permutation of the whole batch)."""


def stream_seed(seed: int, step: int, index: int, stream: int) -> int:
    """A 63-bit seed for draw ``stream`` of item ``index`` at ``step`` of a run seeded ``seed``."""
    state = np.random.SeedSequence([seed, step, index, stream]).generate_state(2, dtype=np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


@dataclass(frozen=True, eq=False)
class TrainItem:
    """One train scenario as GRPO reads it: the planner's view, the world model's past, the expert and the judge.

    ``input`` is what the policy sees at t, ``history`` what the world model sees (frames
    0 .. H-1 of the clip), ``expert`` float32[8, 3] the logged expert trajectory (anchor frame,
    m, m, rad), used only by the ``expert-denoising`` BC term; ``scene`` and
    ``reference_progress`` (m) are what the PDM score judges a plan by, for the alignment
    diagnostic (:mod:`adr1.rl.alignment`); GRPO never trains on them.
    """

    id: str
    input: PlannerInput
    history: History
    expert: np.ndarray
    scene: PDMScene
    reference_progress: float


def curated_ids(store: DatasetStore, split: str) -> list[str]:
    """The scenario ids of ``split`` that the dataset's ``curation.json`` keeps; an error naming the fix when it has none."""
    curation = read_curation(store)
    fix = f"run adr1 curate --data {store.root} --splits {split} val test, or refine with --train-scenarios all"
    if curation is None or split not in curation["splits"]:
        raise ValueError(f"dataset {store.root}: no curation of split {split!r} in {CURATION_FILE}; {fix}")
    stale = stale_reason(curation, store, split, ProgressReferences().scoring)
    if stale is not None:
        raise ValueError(f"dataset {store.root}: {CURATION_FILE} cannot stand for split {split!r}: {stale}; {fix}")
    return list(curation["splits"][split]["kept_ids"])


class ScenarioSampler:
    """The scenarios of one split of a dataset, in a seeded order that depends only on ``(seed, step)``.

    ``batch(step, size)`` is positions ``step * size .. (step + 1) * size - 1`` of the
    concatenated epoch permutations (:class:`~adr1.train.batches.EpochBatches`; epoch ``e``
    permuted by a generator seeded ``(seed, e)``),
    so every scenario is seen once per epoch. ``curated``: only the scenarios the dataset's
    curation keeps (:func:`curated_ids`). Prepared items are cached (``cache`` most recent); EP's
    reference progress of each scenario is computed once.
    """

    def __init__(self, store: DatasetStore, split: str = "train", seed: int = 0, cache: int = 256, curated: bool = False) -> None:
        self.store = store
        self.split = split
        self.seed = int(seed)
        self.ids = curated_ids(store, split) if curated else [e["id"] for e in store.entries(split) if e["kind"] == "scenario"]
        if not self.ids and curated:
            raise ValueError(
                f"dataset {store.root}: split {split!r} holds no scenarios to refine on that its {CURATION_FILE} keeps;"
                " refine with --train-scenarios all"
            )
        if not self.ids:
            raise ValueError(no_scenarios_message(store, [split], " to refine on"))
        self.references = ProgressReferences()
        self.item = lru_cache(maxsize=cache)(self._prepare)
        self.order = EpochBatches(len(self.ids), self._epoch_order)

    def __len__(self) -> int:
        return len(self.ids)

    def _epoch_order(self, epoch: int) -> np.ndarray:
        return np.random.default_rng([self.seed, epoch]).permutation(len(self.ids))

    def _prepare(self, item_id: str) -> TrainItem:
        scenario = self.store.load_scenario(item_id)
        scene = PDMScene.from_scenario(scenario)
        return TrainItem(
            id=item_id,
            input=PlannerInput.from_scenario(scenario),
            history=History.from_clip(scenario.clip),
            expert=np.asarray(scenario.expert_trajectory, dtype=np.float32),
            scene=scene,
            reference_progress=self.references.of(scenario, scene),
        )

    def batch_ids(self, step: int, size: int) -> list[str]:
        """The scenario ids of step ``step`` (0-based) for batches of ``size``."""
        return [self.ids[i] for i in self.order.indices(step, size)]

    def batch(self, step: int, size: int) -> list[TrainItem]:
        """The prepared items of step ``step``."""
        return [self.item(i) for i in self.batch_ids(step, size)]
