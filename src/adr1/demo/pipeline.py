"""``adr1 demo``: every stage of AD-R1 on the built-in procedural world, resumable stage by stage.

The stages, each reading the previous ones' artefacts under ``out``:

==============  ==========================================================================
generate        ``data/``: procedural logs cut into Scenarios (train / val / test by log), test curated (NAVSIM's rule)
synthesize      ``counterfactual/{train,rfb}``: failure clips; ``pictures/counterfactual``
tokenizer       ``world_models/tokenizer``: the VQ scene tokenizer
world-models    ``world_models/{optimistic,iwm}``: the optimistic baseline and the IWM
rfb             ``rfb/<world model>/rfb.json`` for the reference rows and the learned models, ego-centred
pretrain        ``policies/<kind>``: the ego-MLP and the diffusion planners by imitation
refine          ``refined/<planner>-<variant>``: GRPO with each critic of the config
evaluate        ``pdm/<planner>/pdm.json`` on the curated test split; ``pdm-uncurated/<baseline>`` on every test window
results         ``results.json``, pictures and the HTML report ``index.html``
==============  ==========================================================================

``out/demo.json`` records the seed, the config and every finished stage with its wall time; a
rerun skips finished stages and resumes an interrupted one (every stage's own outputs resume).
A rerun may change the settings of stages that have not finished yet, but not of finished ones.
Stage functions get a :class:`Demo` and return nothing.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable

from adr1.io.atomic import atomic_write_bytes
from adr1.demo.config import REFINE_CRITICS, DemoConfig

STATE_FILE = "demo.json"
RFB_MODELS = ("copy-last", "warp-last", "constant-velocity", "oracle", "optimistic", "iwm")
RFB_FRAME = "ego"
"""The demo scores the RFB in per-frame ego-centred grids (the paper's frame); ``adr1 rfb --frame anchor`` gives the other."""
BASELINE_PLANNERS = ("constant-velocity", "rule-based", "expert")
UNCURATED_ROWS = ("constant-velocity", "ego-mlp", "rule-based", "expert")
"""Rows also scored on every test window, to show what curation changes (docs/pdm.md has NAVSIM's navtest beside them)."""


class DemoError(RuntimeError):
    """The demo folder belongs to another configuration or a stage's inputs are missing."""


@dataclass
class Demo:
    """The demo's folder, config, seed and log; paths of every artefact are properties."""

    out: Path
    config: DemoConfig
    seed: int
    progress: bool = True
    say: Callable[[str], None] = print

    data = property(lambda self: self.out / "data")
    counterfactual = property(lambda self: self.out / "counterfactual")
    tokenizer = property(lambda self: self.out / "world_models" / "tokenizer")
    pictures = property(lambda self: self.out / "pictures")

    def world_model(self, name: str) -> Path:
        return self.out / "world_models" / name

    def policy(self, kind: str) -> Path:
        return self.out / "policies" / kind

    def refined(self, planner: str, variant: str) -> Path:
        return self.out / "refined" / f"{planner}-{variant}"

    def rfb(self, name: str) -> Path:
        return self.out / "rfb" / name

    def pdm(self, name: str) -> Path:
        return self.out / "pdm" / name

    def pdm_uncurated(self, name: str) -> Path:
        return self.out / "pdm-uncurated" / name

    def critic(self, variant: str) -> str:
        """The ``--world-model`` of a refinement variant: a demo world model's folder, or a registered name."""
        name = REFINE_CRITICS[variant]["world_model"]
        return str(self.world_model(name)) if name in ("optimistic", "iwm") else name

    def evaluated_planners(self) -> dict[str, str]:
        """Row name → planner argument of ``evaluate`` for every row of the PDM table."""
        rows = {name: name for name in BASELINE_PLANNERS}
        rows["ego-mlp"] = str(self.policy("ego-mlp"))
        rows.update({kind: str(self.policy(kind)) for kind in self.config.planners})
        rows.update({f"{p}+{v}": str(self.refined(p, v)) for p, v in self.config.refinements})
        return rows


def generate_stage(demo: Demo) -> None:
    from adr1.data.store import DatasetStore
    from adr1.planning.curate import curate
    from adr1.world.generate import generate

    generate(demo.data, "tiny", logs=demo.config.logs, seed=demo.seed, workers=demo.config.workers, progress=demo.progress,
             test_logs=demo.config.test_logs)
    curate(DatasetStore.open(demo.data), progress=demo.progress, announce=demo.say)


def synthesize_stage(demo: Demo) -> None:
    from adr1.counterfactual.gallery import render_gallery
    from adr1.counterfactual.pools import synthesize
    from adr1.data.store import DatasetStore

    synthesize(demo.data, demo.counterfactual, train_clips=demo.config.train_clips, rfb_clips=demo.config.rfb_clips,
               seed=demo.seed, progress=demo.progress)
    render_gallery(DatasetStore.open(demo.counterfactual / "train"), DatasetStore.open(demo.data),
                   demo.pictures / "counterfactual", per_mode=3)


def tokenizer_stage(demo: Demo) -> None:
    from adr1.world_model.train_tokenizer import train_tokenizer

    train_tokenizer(demo.data, demo.tokenizer, "tiny", steps=demo.config.tokenizer_steps,
                    batch_size=demo.config.tokenizer_batch, seed=demo.seed, progress=demo.progress)


def world_models_stage(demo: Demo) -> None:
    from adr1.world_model.presets import forecaster_preset
    from adr1.world_model.train_world_model import TrainingSettings, train_world_model

    c = demo.config
    variants = {"optimistic": (forecaster_preset("tiny", tag=False, fidelity_weight=0.0), False),
                "iwm": (forecaster_preset("tiny"), True)}
    for name, (forecaster, counterfactual) in variants.items():
        settings = TrainingSettings(steps=c.world_model_steps, batch_size=c.world_model_batch, counterfactual=counterfactual,
                                    warmup_steps=min(20, c.world_model_steps), seed=demo.seed)
        train_world_model(demo.data, demo.tokenizer, demo.world_model(name), demo.counterfactual / "train", forecaster, settings,
                          progress=demo.progress)


def rfb_stage(demo: Demo) -> None:
    from adr1.benchmark.config import RFBConfig
    from adr1.benchmark.report import write_outputs
    from adr1.benchmark.runner import run_rfb

    config = RFBConfig(frame=RFB_FRAME)
    for name in RFB_MODELS:
        if (demo.rfb(name) / "rfb.json").is_file():
            continue
        model = str(demo.world_model(name)) if name in ("optimistic", "iwm") else name
        result = run_rfb(model, demo.counterfactual / "rfb", config=config, progress=demo.progress)
        result["model"] = name
        write_outputs(result, {"model": model, "data": str(demo.counterfactual / "rfb"), "rfb": result["config"]},
                      demo.rfb(name))


def pretrain_stage(demo: Demo) -> None:
    from adr1.data.store import DatasetStore
    from adr1.planning.registry import trainer

    store = DatasetStore.open(demo.data)
    trainer("ego-mlp")(store, demo.policy("ego-mlp"), steps=demo.config.mlp_steps, seed=demo.seed, progress=demo.progress)
    for kind in demo.config.planners:
        trainer(kind)(store, demo.policy(kind), steps=demo.config.policy_steps, seed=demo.seed, progress=demo.progress)


def refine_stage(demo: Demo) -> None:
    from adr1.rl.config import RefineConfig
    from adr1.rl.refine import refine

    c = demo.config
    for planner, variant in c.refinements:
        switches = {k: v for k, v in REFINE_CRITICS[variant].items() if k != "world_model"}
        config = RefineConfig(group=c.refine_group, batch=c.refine_batch, steps=c.refine_steps, seed=demo.seed,
                              checkpoint_every=max(1, c.refine_steps // 2), **switches)
        demo.say(f"refine {planner} with critic {variant}")
        refine(demo.policy(planner), demo.critic(variant), demo.data, demo.refined(planner, variant), config, progress=demo.progress)


def evaluate_stage(demo: Demo) -> None:
    from adr1.data.store import DatasetStore
    from adr1.planning.evaluate import RESULT_FILE, evaluate

    store = DatasetStore.open(demo.data)
    planners = demo.evaluated_planners()
    runs = [(name, planner, "test", demo.pdm(name)) for name, planner in planners.items()]
    runs += [(name, planners[name], "test-uncurated", demo.pdm_uncurated(name)) for name in UNCURATED_ROWS]
    for name, planner, split, out in runs:
        if (out / RESULT_FILE).is_file():
            continue
        result = evaluate(planner, store, out, split=split, progress=demo.progress, announce=lambda _: None)
        iv = result["intervals"]["pdms"]
        ci = "" if iv["low"] is None else f" [{100 * iv['low']:.1f}, {100 * iv['high']:.1f}]"
        demo.say(f"{name} on {result['split']}{' curated' if result['curated'] else ' uncurated'}: PDMS "
                 f"{100 * result['pdms']:.1f}{ci}, collisions {result['collision_rate']:.1f} %")


def results_stage(demo: Demo) -> None:
    from adr1.demo.results import write_results

    index = write_results(demo)
    demo.say(f"report: {index}")


STAGES: dict[str, Callable[[Demo], None]] = {
    "generate": generate_stage, "synthesize": synthesize_stage, "tokenizer": tokenizer_stage,
    "world-models": world_models_stage, "rfb": rfb_stage, "pretrain": pretrain_stage, "refine": refine_stage,
    "evaluate": evaluate_stage, "results": results_stage,
}


STAGE_FIELDS: dict[str, tuple[str, ...]] = {
    "generate": ("logs", "test_logs", "workers"), "synthesize": ("train_clips", "rfb_clips"),
    "tokenizer": ("tokenizer_steps", "tokenizer_batch"), "world-models": ("world_model_steps", "world_model_batch"),
    "rfb": (), "pretrain": ("mlp_steps", "policy_steps", "planners"),
    "refine": ("refine_steps", "refine_group", "refine_batch", "refinements"), "evaluate": (), "results": (),
}
"""The config fields each stage reads. A rerun may change the fields of stages not yet finished (say, add refinements
after the world models are trained); changing a finished stage's field is refused."""


def _read_state(out: Path, config: DemoConfig, seed: int) -> dict[str, Any]:
    """The folder's state, checked against this run's seed and config (see :data:`STAGE_FIELDS`)."""
    path = out / STATE_FILE
    if not path.is_file():
        return {"config": config.to_dict(), "seed": seed, "stages": {}}
    try:
        state = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DemoError(f"{path}: not JSON ({err}); delete it to start the demo afresh") from None
    if state.get("seed") != seed:
        raise DemoError(f"{path}: field 'seed' is {state.get('seed')!r}, this run asks for {seed}; use another --out or the same seed")
    old, new = state.get("config", {}), config.to_dict()
    changed = {k for k in new if old.get(k) != new[k]}
    touched = [stage for stage in state["stages"] if set(STAGE_FIELDS[stage]) & changed]
    if touched:
        fields = sorted(changed & set().union(*(STAGE_FIELDS[stage] for stage in touched)))
        raise DemoError(f"{path}: finished stages {touched} were run with other values of {fields}; "
                        "use another --out or the same settings")
    state["config"] = new
    return state


def run_demo(out: str | os.PathLike[str], seed: int = 0, config: DemoConfig = DemoConfig(), progress: bool = True,
             say: Callable[[str], None] = print) -> Path:
    """Run (or resume) every stage into ``out``; returns the path of the HTML report."""
    demo = Demo(Path(out).resolve(), config, seed, progress, say)
    demo.out.mkdir(parents=True, exist_ok=True)
    state = _read_state(demo.out, config, seed)
    for number, (name, stage) in enumerate(STAGES.items(), 1):
        if name in state["stages"]:
            say(f"[{number}/{len(STAGES)}] {name}: done in an earlier run ({state['stages'][name]:.0f} s)")
            continue
        say(f"[{number}/{len(STAGES)}] {name} ...")
        start = time.perf_counter()
        stage(demo)
        state["stages"][name] = time.perf_counter() - start
        atomic_write_bytes(demo.out / STATE_FILE, (json.dumps(state, indent=1) + "\n").encode())
        say(f"[{number}/{len(STAGES)}] {name}: {state['stages'][name]:.0f} s")
    return demo.out / "index.html"
