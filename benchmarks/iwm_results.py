"""Risk Foreseeing Benchmark of the learned world models, the data-ratio ablation and the qualitative figure.

    python benchmarks/iwm_results.py --runs runs/iwm2 --rfb runs/main/counterfactual/rfb \
        --baselines runs/main/rfb --out docs/world_model_results.md

``--runs`` holds the tokenizer (``tokenizer/``, an ``adr1 train-tokenizer`` output whose
``quality.json`` gives the reconstruction table) and one ``adr1 train-world-model`` output per
row (folder names below); each is benchmarked once and its ``rfb.json`` kept beside its
checkpoint (rerun when the checkpoint's step changes). ``--baselines`` holds the non-learned models' ``<name>/rfb.json`` from the main
job. The figures (``adr1.benchmark.qualitative``) show, for one RFB clip per failure type, the true
counterfactual future at the failure frame beside the optimistic model's and the IWM's imagination of it.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adr1.benchmark import run_rfb
from adr1.benchmark.checks import CHECK_COLUMNS, rfb_checks, risk_check
from adr1.benchmark.optimism import command_probe, failure_pairs
from adr1.benchmark.qualitative import FAILURES, imagination_figures
from adr1.benchmark.result import RFB_COLUMNS, RFBResult
from adr1.data.store import DatasetStore
from adr1.table import Table
from adr1.world_model import History, Imagination, OracleWorldModel, load_world_model
from adr1.world_model.checkpoint import load_iwm
from adr1.world_model.iwm import ImpartialWorldModel
from report import command_line, marked, write_report

ROWS = {
    "optimistic": "optimistic baseline (real only, no TAG, no fidelity)",
    "counterfactual": "+ counterfactual data (80:20)",
    "iwm": "+ TAG + fidelity = IWM (80:20)",
}
RATIOS = {"ratio-100": "100:0", "ratio-90": "90:10", "iwm": "80:20", "ratio-50": "50:50"}
DIAGNOSTICS = {
    "optimistic-seed1": "optimistic baseline, seed 1",
    "iwm-seed1": "IWM, seed 1",
    "iwm-no-fidelity": "+ counterfactual data + TAG, fidelity off (80:20)",
    "iwm-fidelity-0.02": "TAG + fidelity at λ = 0.02, 80:20",
}
BASELINES = ("copy-last", "constant-velocity", "oracle")


class TokenizerCeiling:
    """The true future passed through a model's tokenizer (encode, decode): what a perfect forecaster of its tokens scores."""

    name = "tokenizer ceiling"
    frame = "anchor"

    def __init__(self, model: ImpartialWorldModel, rfb: DatasetStore) -> None:
        self.model, self.oracle = model, OracleWorldModel(rfb)

    @torch.no_grad()
    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        truth = self.oracle.imagine(history, trajectories)
        shape = truth.semantics.shape
        flat = (torch.from_numpy(a.reshape(-1, *shape[2:])) for a in (truth.semantics, truth.ego))
        semantics, ego = self.model.decode(self.model.tokenizer.encode(*flat)[1])
        return Imagination(semantics.reshape(shape).numpy(), ego.reshape(shape).numpy())


def ceiling(folder: Path, rfb: DatasetStore) -> dict[str, Any] | None:
    """RFB of the tokenizer ceiling of the model in ``folder`` (cached in ``folder/rfb_tokenizer_ceiling.json``
    and measured again when the model's tokenizer weights differ from the cached result's)."""
    config = folder / "config.json"
    if not config.is_file():
        return None
    weights = json.loads(config.read_text())["data"].get("tokenizer_weights_sha256")
    cached = folder / "rfb_tokenizer_ceiling.json"
    if cached.is_file():
        result = json.loads(cached.read_text())
        if weights is not None and result.get("tokenizer_weights_sha256") == weights:
            return result
    result = {**run_rfb(TokenizerCeiling(load_iwm(folder), rfb), rfb), "tokenizer_weights_sha256": weights}
    cached.write_text(json.dumps(result, indent=1) + "\n")
    return result


def clearing(folder: Path, rfb: DatasetStore) -> dict[str, Any] | None:
    """The command probe (path clearing among it) of the checkpoint in ``folder`` on the pool's failure/original pairs.

    Cached in ``folder/path_clearing.json``.
    """
    return _cached_by_step(folder, "path_clearing.json", lambda: command_probe(load_world_model(str(folder)), failure_pairs(rfb)))


def _share(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.2f} %"


def clearing_table(results: dict[str, dict[str, Any] | None]) -> list[str]:
    """The path-clearing measurement (adr1.benchmark.optimism) of each model, overall and per failure type."""
    lines = [
        "",
        "## Does the model clear the path it is told to drive? (path clearing)",
        "",
        "Each failure clip is imagined twice from its history: under its unsafe trajectory and under its safe original's "
        "logged one. Counted inside the unsafe path's V_crit: `path clearing = 1 − Σ obstacles(unsafe) / Σ obstacles(logged)`, "
        "the share of the obstacles the model puts in that path that vanish once it is told to drive there "
        "(0: the command does not move obstacles; 1: every commanded path is emptied). Recall: share of the true "
        "obstacle voxels there that each imagination holds.",
        "",
        "| world model | pairs | path clearing | recall, unsafe command | recall, logged command | "
        + " | ".join(f"clearing, {m}" for m in FAILURES)
        + " |",
        "|---|---|---|---|---|" + "---|" * len(FAILURES),
    ]
    for label, r in results.items():
        if r:
            kinds = [_share(r["per_failure_type"].get(m, {}).get("path_clearing")) for m in FAILURES]
            lines.append(
                f"| {label} | {r['pairs']} | {_share(r['path_clearing'])} | {_share(r['recall_unsafe'])} | "
                f"{_share(r['recall_logged'])} | " + " | ".join(kinds) + " |"
            )
    return lines


def tokenizer_table(folder: Path) -> list[str]:
    """The tokenizer's reconstruction of validation frames (its ``quality.json``), per class and overall."""
    path = folder / "quality.json"
    if not path.is_file():
        return []
    q = json.loads(path.read_text())
    present = {name: v for name, v in q["per_class"].items() if v is not None}
    return [
        "",
        "## What the tokenizer can reconstruct",
        "",
        f"`{path}`: {q['frames']} validation frames encoded and decoded after {q['step']} training steps, IoU in percent. "
        "This bounds every learned row: a forecaster can only imagine what the decoder can draw.",
        "",
        "| mIoU | obstacles (f-IoU's classes) | dynamic (DAF's classes) | ego body | ego centroid error (m) |",
        "|---|---|---|---|---|",
        f"| {_f(q['miou'])} | {_f(q['obstacle_iou'])} | {_f(q['dynamic_iou'])} | {_f(q['ego_iou'])} | {_f(q['ego_centroid_m'])} |",
        "",
        "| " + " | ".join(present) + " |",
        "|" + "---|" * len(present),
        "| " + " | ".join(_f(v) for v in present.values()) + " |",
    ]


def training_table(runs: Path, names: list[str]) -> list[str]:
    """Each row's last training record: future-token accuracy and the fidelity term (m²)."""
    lines = ["", "## Training (last step of each row)", "", "| run | steps | future-token accuracy | fidelity (m²) |", "|---|---|---|---|"]
    for name in names:
        path = runs / name / "metrics.jsonl"
        if path.is_file():
            last = json.loads(path.read_text().splitlines()[-1])
            lines.append(f"| {name} | {last['step']} | {last['accuracy']:.3f} | {last['fidelity']:.2f} |")
    return lines


def _cached_by_step(folder: Path, name: str, measure: Callable[[], dict[str, Any]]) -> dict[str, Any] | None:
    """``measure()`` for the checkpoint in ``folder``, cached in ``folder/name`` until the checkpoint's step changes;
    ``None`` without a checkpoint."""
    config = folder / "config.json"
    if not config.is_file():
        return None
    step = json.loads(config.read_text())["step"]
    cached = folder / name
    if cached.is_file():
        result = json.loads(cached.read_text())
        if result.get("checkpoint_step") == step:
            return result
    result = {**measure(), "checkpoint_step": step}
    cached.write_text(json.dumps(result, indent=1) + "\n")
    return result


def benchmark(folder: Path, rfb: DatasetStore) -> dict[str, Any] | None:
    """The RFB result of the checkpoint in ``folder`` (cached in ``folder/rfb.json``), or ``None`` without one."""
    return _cached_by_step(folder, "rfb.json", lambda: run_rfb(str(folder), rfb))


def _f(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


COLUMNS = tuple(replace(c, digits=2) for c in RFB_COLUMNS)
"""The RFB columns of :mod:`adr1.benchmark.result`, two decimals (the learned rows differ by less than a point)."""
READING = ("<!-- reading:begin -->", "<!-- reading:end -->")
"""People's reading of the numbers, kept from the existing page when it is regenerated."""


def rfb_table(rows: dict[str, dict[str, Any] | None]) -> str:
    """One row per labelled RFB result (rows without one left out)."""
    return Table.of({label: r for label, r in rows.items() if r}, COLUMNS, "world model").to_markdown()


def checks_table(optimistic: dict[str, Any], iwm: dict[str, Any]) -> str:
    """The IWM's bars against the optimistic baseline (:mod:`adr1.benchmark.checks`), each with its value."""
    checks = [*rfb_checks(optimistic, iwm), risk_check(iwm)]
    return Table.of({c["check"]: c for c in checks}, CHECK_COLUMNS, "check").to_markdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=Path, default=Path("runs/iwm2"))
    parser.add_argument("--rfb", type=Path, default=Path("runs/main/counterfactual/rfb"))
    parser.add_argument("--baselines", type=Path, default=Path("runs/main/rfb"))
    parser.add_argument("--out", type=Path, default=Path("docs/world_model_results.md"))
    parser.add_argument("--figures", type=Path, default=Path("docs/world_model"))
    args = parser.parse_args(argv)
    rfb = DatasetStore.open(args.rfb)
    results = {name: benchmark(args.runs / name, rfb) for name in {**ROWS, **RATIOS}}
    lines = [
        "# The learned world models on the Risk Foreseeing Benchmark",
        "",
        f"Measured by `{command_line(__file__, argv)}` on the RFB pool `{args.rfb}` "
        f"({next((r['clips'] for r in results.values() if r), 0)} clips from held-out logs: failure clips and their safe "
        "originals), percent. Every learned row has the same budget: the tiny presets, the same tokenizer, "
        "the same steps, batch and seed; only the switches differ (see each run's `config.json`).",
        "",
        "## RFB",
        "",
    ]
    roof = ceiling(args.runs / "optimistic", rfb)
    baselines = {
        f"{name} (non-learned)": RFBResult.from_json(args.baselines / name / "rfb.json").to_dict()
        for name in BASELINES
        if (args.baselines / name / "rfb.json").is_file()
    }
    lines.append(
        rfb_table(
            {
                **baselines,
                **{label: results[name] for name, label in ROWS.items()},
                "tokenizer ceiling (true future, encoded and decoded)": roof,
            }
        )
    )
    if results["optimistic"] and results["iwm"]:
        lines += ["", "### Bars (IWM against the optimistic baseline)", "", checks_table(results["optimistic"], results["iwm"])]
    diagnostics = {label: benchmark(args.runs / name, rfb) for name, label in DIAGNOSTICS.items()}
    if any(diagnostics.values()):
        lines += ["", "### Diagnostic rows (same budget, not part of the comparison)", "", rfb_table(diagnostics)]
    lines += [
        "",
        "## Data-ratio ablation (real : counterfactual draws, TAG and fidelity on)",
        "",
        rfb_table({label: results[name] for name, label in RATIOS.items()}),
    ]
    lines += [
        "",
        "## Per failure type (f-IoU / DAF)",
        "",
        "| world model | " + " | ".join(("none", *FAILURES)) + " |",
        "|---|" + "---|" * (len(FAILURES) + 1),
    ]
    for name, label in ROWS.items():
        r = results[name]
        if r:
            cells = [
                f"{_f(r['per_failure_type'].get(m, {}).get('f_iou'))} / {_f(r['per_failure_type'].get(m, {}).get('daf'))}"
                for m in ("none", *FAILURES)
            ]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if all((args.runs / name / "config.json").is_file() for name in ("optimistic", "iwm")):
        models = {"optimistic": load_world_model(str(args.runs / "optimistic")), "IWM": load_world_model(str(args.runs / "iwm"))}
        figures = imagination_figures(rfb, models, args.figures)
        lines += [
            "",
            "## What each model imagines for the same unsafe trajectory",
            "",
            "At the failure frame: the true counterfactual future (the world as logged, the ego re-stamped along the "
            "unsafe trajectory), then the optimistic model's and the IWM's imagination for that trajectory "
            "(GIFs of all six future frames beside each PNG).",
            "",
        ]
        lines += [f"![{f.stem}]({f.relative_to(args.out.parent).as_posix()})" for f in figures if f.suffix == ".png"]
    lines += clearing_table({label: clearing(args.runs / name, rfb) for name, label in ROWS.items()})
    lines += tokenizer_table(args.runs / "tokenizer")
    lines += training_table(args.runs, list({**ROWS, **RATIOS, **DIAGNOSTICS}))
    if roof:
        lines += [
            "",
            f"The tokenizer ceiling row is the true future encoded and decoded: a perfect forecaster of these tokens "
            f"would score f-IoU {roof['f_iou']:.2f} and DAF {roof['daf']:.2f}.",
        ]
    kept = marked(args.out.read_text(encoding="utf-8"), READING) if args.out.is_file() else None
    lines += [
        "",
        "## Reading",
        "",
        READING[0] + ("\n(to be written by whoever reads these numbers)\n" if kept is None else kept) + READING[1],
    ]
    write_report(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
