"""``adr1 demo``: every stage of AD-R1 on the built-in procedural world, resumable stage by stage.

The stages, each reading the previous ones' artefacts under ``out``:

==============  ==========================================================================
generate        ``data/``: procedural logs cut into Scenarios (train / val / test by log), test curated (NAVSIM's rule)
synthesize      ``counterfactual/{train,rfb}``: failure clips; ``pictures/counterfactual``
tokenizer       ``world_models/tokenizer`` (real + counterfactual frames) and ``world_models/tokenizer-real`` (real only), ego-centred
world-models    ``world_models/{optimistic,iwm}``: the optimistic baseline and the IWM, ego-centred, each on its tokenizer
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
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from adr1.benchmark.config import RFBConfig
from adr1.benchmark.report import write_outputs, write_probe
from adr1.benchmark.runner import run_probe, run_rfb
from adr1.counterfactual.gallery import render_gallery
from adr1.counterfactual.pools import synthesize
from adr1.data.store import DatasetStore
from adr1.demo.config import REFINE_CRITICS, DemoConfig
from adr1.demo.folder import PROBED_MODELS, RFB_MODELS, STATE_FILE, UNCURATED_ROWS, Demo, DemoError, preset_flag, preset_of
from adr1.demo.results import write_results
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import read_json_object
from adr1.planning.curate import curate
from adr1.planning.evaluate import RESULT_FILE, evaluate
from adr1.planning.registry import pretraining, trainer
from adr1.rl.config import RefineConfig
from adr1.rl.refine import refine
from adr1.train.checkpoint import CONFIG_FILE
from adr1.train.device import DEFAULT_DEVICE, to_device
from adr1.train.run import differing_fields
from adr1.world.generate import generate
from adr1.world_model import load_world_model
from adr1.world_model.presets import TOKENIZER_TRAINING, WORLD_MODEL_TRAINING, MixingSettings, forecaster_preset
from adr1.world_model.train_tokenizer import train_tokenizer
from adr1.world_model.train_world_model import train_world_model

RFB_FRAME = "ego"
"""The demo scores the RFB in per-frame ego-centred grids (the paper's frame); ``adr1 rfb --frame anchor`` gives the other."""


def generate_stage(demo: Demo) -> None:
    generate(
        demo.data,
        "tiny",
        logs=demo.config.logs,
        seed=demo.seed,
        workers=demo.config.workers,
        progress=demo.progress,
        test_logs=demo.config.test_logs,
    )
    curate(DatasetStore.open(demo.data), progress=demo.progress, announce=demo.say, references=demo.references)


def synthesize_stage(demo: Demo) -> None:
    synthesize(
        demo.data,
        demo.counterfactual,
        train_clips=demo.config.train_clips,
        rfb_clips=demo.config.rfb_clips,
        seed=demo.seed,
        progress=demo.progress,
    )
    render_gallery(
        DatasetStore.open(demo.counterfactual / "train"), DatasetStore.open(demo.data), demo.pictures / "counterfactual", per_mode=3
    )


def tokenizer_stage(demo: Demo) -> None:
    settings = replace(TOKENIZER_TRAINING, steps=demo.config.tokenizer_steps, batch_size=demo.config.tokenizer_batch, seed=demo.seed)
    for counterfactual in (True, False):
        train_tokenizer(
            demo.data,
            demo.tokenizer_for(counterfactual),
            "tiny",
            settings,
            progress=demo.progress,
            device=demo.device,
            counterfactual=demo.counterfactual / "train" if counterfactual else None,
        )


def world_models_stage(demo: Demo) -> None:
    for counterfactual in (True, False):
        if not (demo.tokenizer_for(counterfactual) / CONFIG_FILE).is_file():
            raise DemoError(
                f"{demo.tokenizer_for(counterfactual)}: no tokenizer; this folder's tokenizer stage ran before adr1 trained one "
                "tokenizer per world model (issue 13): delete 'tokenizer' and the later stages from demo.json's 'stages', "
                "or use a new --out"
            )
    c = demo.config
    variants = {"optimistic": (forecaster_preset("tiny", tag=False, fidelity_weight=0.0), False), "iwm": (forecaster_preset("tiny"), True)}
    settings = replace(
        WORLD_MODEL_TRAINING,
        steps=c.world_model_steps,
        batch_size=c.world_model_batch,
        warmup_steps=min(WORLD_MODEL_TRAINING.warmup_steps, c.world_model_steps),
        seed=demo.seed,
    )
    for name, (forecaster, counterfactual) in variants.items():
        mixing = MixingSettings(no_counterfactual=not counterfactual)
        train_world_model(
            demo.data,
            demo.tokenizer_for(counterfactual),
            demo.world_model(name),
            demo.counterfactual / "train",
            forecaster,
            settings,
            mixing,
            progress=demo.progress,
            device=demo.device,
        )


def rfb_stage(demo: Demo) -> None:
    config = RFBConfig(frame=RFB_FRAME)
    for name in RFB_MODELS:
        if (demo.rfb(name) / "rfb.json").is_file():
            continue
        data = DatasetStore.open(demo.counterfactual / "rfb")
        source = str(demo.world_model(name)) if name in ("optimistic", "iwm") else name
        model = to_device(load_world_model(source, data=data, frame=config.frame), demo.device)
        result = run_rfb(model, data, config=config, progress=demo.progress)
        result["model"] = name
        if name in PROBED_MODELS:
            write_probe(run_probe(model, data, config=config, progress=demo.progress), demo.rfb(name))
        write_outputs(result, {"model": source, "data": str(data.root), "rfb": result["config"]}, demo.rfb(name))


def pretrain_stage(demo: Demo) -> None:
    store = DatasetStore.open(demo.data)
    for kind, steps in (("ego-mlp", demo.config.mlp_steps), *((kind, demo.config.policy_steps) for kind in demo.config.planners)):
        settings = replace(pretraining(kind), steps=steps, seed=demo.seed)
        trainer(kind)(store, demo.policy(kind), settings=settings, progress=demo.progress, device=demo.device)


def refine_config(demo: Demo, variant: str) -> RefineConfig:
    """The GRPO settings of refinement ``variant`` (:data:`~adr1.demo.config.REFINE_CRITICS`) in this demo."""
    c = demo.config
    switches = {k: v for k, v in REFINE_CRITICS[variant].items() if k not in ("world_model", "budget")}
    short = REFINE_CRITICS[variant].get("budget") == "short"
    steps = c.short_refine_steps if short else c.refine_steps
    return RefineConfig(
        group=c.short_refine_group if short else c.refine_group,
        batch_size=c.short_refine_batch if short else c.refine_batch,
        steps=steps,
        seed=demo.seed,
        checkpoint_every=max(1, steps // 2),
        train_scenarios=c.refine_scenarios,
        device=demo.device,
        **switches,
    )


def refine_stage(demo: Demo) -> None:
    for planner, variant in demo.config.refinements:
        demo.say(f"refine {planner} with critic {variant}")
        config = refine_config(demo, variant)
        refine(demo.policy(planner), demo.critic(variant), demo.data, demo.refined(planner, variant), config, progress=demo.progress)


def evaluate_stage(demo: Demo) -> None:
    store = DatasetStore.open(demo.data)
    planners = demo.evaluated_planners()
    runs = [(name, planner, "test", demo.pdm(name)) for name, planner in planners.items()]
    runs += [(name, planners[name], "test-uncurated", demo.pdm_uncurated(name)) for name in UNCURATED_ROWS]
    for name, planner, split, out in runs:
        if (out / RESULT_FILE).is_file():
            continue
        result = evaluate(
            planner,
            store,
            out,
            split=split,
            progress=demo.progress,
            announce=lambda _: None,
            references=demo.references,
            device=demo.device,
        )
        iv = result["intervals"]["pdms"]
        ci = "" if iv["low"] is None else f" [{100 * iv['low']:.1f}, {100 * iv['high']:.1f}]"
        demo.say(
            f"{name} on {result['split']}{' curated' if result['curated'] else ' uncurated'}: PDMS "
            f"{100 * result['pdms']:.1f}{ci}, collisions {result['collision_rate']:.1f} %"
        )


def results_stage(demo: Demo) -> None:
    index = write_results(demo)
    demo.say(f"report: {index}")


STAGES: dict[str, Callable[[Demo], None]] = {
    "generate": generate_stage,
    "synthesize": synthesize_stage,
    "tokenizer": tokenizer_stage,
    "world-models": world_models_stage,
    "rfb": rfb_stage,
    "pretrain": pretrain_stage,
    "refine": refine_stage,
    "evaluate": evaluate_stage,
    "results": results_stage,
}


STAGE_FIELDS: dict[str, tuple[str, ...]] = {
    "generate": ("logs", "test_logs", "workers"),
    "synthesize": ("train_clips", "rfb_clips"),
    "tokenizer": ("tokenizer_steps", "tokenizer_batch"),
    "world-models": ("world_model_steps", "world_model_batch"),
    "rfb": (),
    "pretrain": ("mlp_steps", "policy_steps", "planners"),
    "refine": (
        "refine_steps",
        "refine_group",
        "refine_batch",
        "short_refine_steps",
        "short_refine_group",
        "short_refine_batch",
        "refine_scenarios",
        "refinements",
    ),
    "evaluate": (),
    "results": (),
}
"""The config fields each stage reads. A rerun may change the fields of stages not yet finished (say, add refinements
after the world models are trained); changing a finished stage's field is refused."""


def _read_state(out: Path, config: DemoConfig, seed: int) -> dict[str, Any]:
    """The folder's state, checked against this run's seed and config (see :data:`STAGE_FIELDS`)."""
    path = out / STATE_FILE
    if not path.is_file():
        return {"config": config.to_dict(), "seed": seed, "stages": {}}
    state = read_json_object(path, DemoError, f"{path}: missing")
    stages = state.get("stages")
    if not isinstance(stages, dict) or not all(name in STAGES and isinstance(t, (int, float)) for name, t in stages.items()):
        raise DemoError(
            f"{path}: field 'stages' must map stage names ({', '.join(STAGES)}) to seconds; delete the file to rerun every stage"
        )
    if not isinstance(state.get("config"), dict):
        raise DemoError(f"{path}: field 'config' must be a JSON object of DemoConfig fields; delete the file to rerun every stage")
    if state.get("seed") != seed:
        raise DemoError(f"{path}: field 'seed' is {state.get('seed')!r}, this run asks for {seed}; use another --out or the same seed")
    old, new = state.get("config", {}), config.to_dict()
    read = set().union(*(STAGE_FIELDS[stage] for stage in state["stages"]))
    diffs = differing_fields({k: old.get(k) for k in sorted(read)}, {k: new[k] for k in sorted(read)})
    if diffs:
        changed = {k for k in read if old.get(k) != new[k]}
        touched = [stage for stage in state["stages"] if set(STAGE_FIELDS[stage]) & changed]
        made_by, asked = preset_of(old), preset_of(new)
        if made_by is not None and asked is not None:
            flag = preset_flag(made_by)
            raise DemoError(
                f"{out}: this folder was made by `adr1 demo {flag}` (preset {made_by}), this run asks for preset {asked}; "
                f"rerun with {flag}, or use a new --out"
            )
        raise DemoError(
            f"{path}: finished stages {touched} were run with other settings: field {'; field '.join(diffs)}; "
            "use another --out or the same settings"
        )
    state["config"] = new
    return state


def run_demo(
    out: str | os.PathLike[str],
    seed: int = 0,
    config: DemoConfig = DemoConfig(),
    progress: bool = True,
    say: Callable[[str], None] = print,
    device: str = DEFAULT_DEVICE,
) -> Path:
    """Run (or resume) every stage into ``out``; returns the path of the HTML report.

    ``device`` is where every model trains, imagines and plans (:func:`~adr1.train.device.resolve_device`);
    it is not a setting of the folder, so a run may resume on another device.
    """
    demo = Demo(Path(out).resolve(), config, seed, progress, say, device=device)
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
