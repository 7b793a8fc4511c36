"""The frame × data study of the learned world models on the Risk Foreseeing Benchmark (issue 13, item 4).

    python benchmarks/world_model_study.py --runs runs/study --seeds 0 1 --reuse seed0=runs/demo \
        --baselines runs/demo/rfb --out docs/world_model_results.md

(the real store, the counterfactual training pool and the RFB pool default to the demo's:
``runs/demo/data``, ``runs/demo/counterfactual/train``, ``runs/demo/counterfactual/rfb``).

Rows: the frame a learned model reads and imagines in (``ego``: per-frame ego-centred grids;
``anchor``: the clip's anchor frame) × its training data (``real``: real clips only, a tokenizer
trained on real frames, no TAG, no fidelity: the optimistic baseline; ``real+cf``: a tokenizer
trained on real and counterfactual frames, the forecaster on 80:20 real:counterfactual draws with
TAG and the fidelity loss: the IWM), at every ``--seeds`` seed, beside the non-learned references
(copy-last, warp-last, constant-velocity, oracle) and each tokenizer's ceiling (the true future
encoded and decoded), all on the same RFB pool, scored ego-centred with the headline on failure clips.

``--runs`` holds per seed ``seed<S>/tokenizer-real/`` and ``seed<S>/tokenizer-cf/`` (trained in the
ego frame and shared by both frames' rows, unless ``--frame-tokenizers`` trains
``seed<S>/tokenizer-<real|cf>-anchor/`` for the anchor rows) and ``seed<S>/<frame>-<data>/`` (one
world-model run per row). A missing or unfinished run is trained (an unfinished one resumes from its
checkpoint), a finished one reused. ``--reuse seed0=runs/demo`` takes the demo's ``optimistic`` and
``iwm`` models (``world_models/``) as the ``real`` and ``real+cf`` rows of the frame they declare,
with the demo's tokenizers found by the weights hash their models record.

Every result is cached: a learned row's ``rfb.json``, ``probe.json`` and ``rfb_tokenizer_ceiling.json``
beside its checkpoint (a reused row's under ``seed<S>/reused/<row>/``), the references' under
``references/<name>/``, each keyed by checkpoint, step and pool, and measured again when one changes.
``--baselines`` supplies the references' ``<name>/rfb.json`` (as the demo writes them) when they
were measured on this pool. Comparisons are paired differences on the same clips with 95 %
log-bootstrap intervals (:func:`adr1.benchmark.compare_rfb`); pooled over seeds, each clip's
counts are summed over the seeds first (the unit of resampling stays the log).
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adr1.benchmark import RFBConfig, compare_rfb, headline_intervals, run_rfb
from adr1.benchmark.optimism import command_probe, failure_pairs, summarize_probe
from adr1.benchmark.qualitative import FAILURES, imagination_figures
from adr1.benchmark.result import RFB_HEADLINE
from adr1.compare.files import verdict
from adr1.data.store import REQUIRED_ENTRY_KEYS, DatasetStore
from adr1.demo.config import DemoConfig
from adr1.io.atomic import atomic_write_bytes
from adr1.table import Table, interval_text
from adr1.train.checkpoint import CONFIG_FILE
from adr1.world_model import History, Imagination, OracleWorldModel, load_world_model
from adr1.world_model.checkpoint import load_iwm, read_iwm_config
from adr1.world_model.frames import imagination_in_frame
from adr1.world_model.presets import TOKENIZER_TRAINING, WORLD_MODEL_TRAINING, MixingSettings, forecaster_preset
from adr1.world_model.tokenizer import SceneTokenizer, class_ids
from adr1.world_model.train_tokenizer import QUALITY_FILE, read_tokenizer_config, train_tokenizer, weights_sha256
from adr1.world_model.train_world_model import train_world_model
from report import command_line, marked, write_report

FRAMES = ("ego", "anchor")
DATA = ("real", "real+cf")
DATA_LABELS = {"real": "real (optimistic baseline)", "real+cf": "real + cf (IWM)"}
LABELS = {f"{frame}-{data}": f"{frame}, {DATA_LABELS[data]}" for data in DATA for frame in FRAMES}
"""The table label of each learned row (``<frame>-<data>``)."""
TOKENIZER_OF = {"real": "tokenizer-real", "real+cf": "tokenizer-cf"}
"""The tokenizer folder of each data condition (real frames only; real and counterfactual frames)."""
DEMO_ROWS = {"optimistic": "real", "iwm": "real+cf"}
"""The demo's world models (``world_models/<name>``) and the data condition each is a row of."""
REFERENCES = ("copy-last", "warp-last", "constant-velocity", "oracle")
TRIVIAL = ("copy-last", "warp-last")
"""The references every learned row is compared with."""
PROBE_FIELDS: tuple[tuple[str, str, float], ...] = (
    ("path clearing %", "path_clearing", 100.0),
    ("world change %", "world_change", 100.0),
    ("world change in V_crit %", "world_change_critical", 100.0),
    ("ego IoU %", "ego_iou", 100.0),
    ("ego IoU, logged command %", "ego_iou_logged", 100.0),
    ("ego centroid error (m)", "ego_centroid_error_m", 1.0),
    ("ego centroid error, logged (m)", "ego_centroid_error_m_logged", 1.0),
    ("ego missing %", "ego_missing_share", 100.0),
)
"""``(header, key, scale)`` of the probe table: each number of the command probe, with its ``<key>_ci`` where it has one."""
READING = ("<!-- reading:begin -->", "<!-- reading:end -->")
"""People's reading of the numbers, kept from the existing page when it is regenerated."""
PLACEHOLDER = "\n(to be written by whoever reads these numbers)\n"


@dataclass(frozen=True)
class Row:
    """One learned row at one seed: its checkpoint folder, where its results are cached and its tokenizer folder."""

    seed: int
    frame: str
    data: str
    folder: Path
    cache: Path
    tokenizer: Path | None
    reused: bool = False

    @property
    def key(self) -> str:
        return f"{self.frame}-{self.data}"

    @property
    def label(self) -> str:
        return LABELS[self.key]


def say(text: str) -> None:
    print(f"[study] {text}", flush=True)


# -- training ----------------------------------------------------------------------------------


def _config(folder: Path) -> dict[str, Any] | None:
    path = folder / CONFIG_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def finished(folder: Path, steps: int, batch: int, seed: int) -> bool:
    """Whether ``folder`` holds a checkpoint at its last step of a run of these steps, batch and seed."""
    config = _config(folder)
    if config is None:
        return False
    training = config.get("training", {})
    return config.get("step") == steps and (training.get("steps"), training.get("batch_size"), training.get("seed")) == (steps, batch, seed)


def ensure_tokenizer(folder: Path, data: str, frame: str, seed: int, args: argparse.Namespace) -> None:
    """Train (or resume) the tokenizer of ``data`` in ``frame`` into ``folder`` unless it is finished."""
    if finished(folder, args.steps_tokenizer, args.batch_tokenizer, seed) and _config(folder).get("data", {}).get("frame") == frame:
        say(f"reusing tokenizer {folder}")
        return
    say(f"training tokenizer {folder} ({data} frames, {frame} frame, {args.steps_tokenizer} steps of {args.batch_tokenizer})")
    start = time.perf_counter()
    train_tokenizer(
        args.data,
        folder,
        "tiny",
        replace(TOKENIZER_TRAINING, steps=args.steps_tokenizer, batch_size=args.batch_tokenizer, seed=seed),
        progress=True,
        frame=frame,
        counterfactual=args.counterfactual if data == "real+cf" else None,
    )
    say(f"tokenizer {folder}: {time.perf_counter() - start:.0f} s")


def ensure_world_model(row: Row, args: argparse.Namespace) -> None:
    """Train (or resume) the world model of ``row`` unless it is finished (or reused)."""
    if row.reused:
        say(f"reusing world model {row.folder}")
        return
    if row.tokenizer is None:
        raise ValueError(f"{row.folder}: no tokenizer for the {row.data} rows of seed {row.seed} (see the --reuse message above)")
    if finished(row.folder, args.steps_world_model, args.batch, row.seed) and read_iwm_config(row.folder)["data"].get(
        "tokenizer_weights_sha256"
    ) == weights_sha256(row.tokenizer):
        say(f"reusing world model {row.folder}")
        return
    counterfactual = row.data == "real+cf"
    forecaster = forecaster_preset("tiny", frame=row.frame, **({} if counterfactual else {"tag": False, "fidelity_weight": 0.0}))
    steps = args.steps_world_model
    settings = replace(
        WORLD_MODEL_TRAINING,
        steps=steps,
        batch_size=args.batch,
        warmup_steps=min(WORLD_MODEL_TRAINING.warmup_steps, steps),
        seed=row.seed,
    )
    say(f"training world model {row.folder} ({row.label}, {steps} steps of {args.batch})")
    start = time.perf_counter()
    train_world_model(
        args.data,
        row.tokenizer,
        row.folder,
        args.counterfactual,
        forecaster,
        settings,
        MixingSettings(no_counterfactual=not counterfactual),
        progress=True,
    )
    say(f"world model {row.folder}: {time.perf_counter() - start:.0f} s")


# -- which runs --------------------------------------------------------------------------------


def parse_reuse(values: Sequence[str]) -> dict[int, Path]:
    """``["seed0=runs/demo"]`` as ``{0: Path("runs/demo")}``."""
    out = {}
    for value in values:
        name, sep, folder = value.partition("=")
        if not sep or not name.startswith("seed") or not name[4:].isdigit() or not folder:
            raise ValueError(f"--reuse {value!r}: expected seed<S>=DEMO_FOLDER, e.g. seed0=runs/demo")
        out[int(name[4:])] = Path(folder)
    return out


def demo_tokenizer(demo: Path, sha256: str | None) -> Path | None:
    """The tokenizer folder under ``demo/world_models`` whose weights hash ``sha256``, if any."""
    for folder in sorted((demo / "world_models").iterdir()):
        try:
            read_tokenizer_config(folder)
        except (OSError, ValueError):
            continue
        if weights_sha256(folder) == sha256:
            return folder
    return None


def reused_rows(seed: int, demo: Path, runs: Path) -> tuple[list[Row], dict[str, Path | None]]:
    """The rows ``demo``'s world models stand for at ``seed`` and the tokenizer of each data condition they bring."""
    state = demo / "demo.json"
    if not state.is_file():
        raise ValueError(f"--reuse seed{seed}={demo}: no {state}; run adr1 demo --out {demo} first")
    demo_seed = json.loads(state.read_text()).get("seed")
    if demo_seed != seed:
        raise ValueError(f"--reuse seed{seed}={demo}: that demo ran with seed {demo_seed}; reuse it as seed{demo_seed}")
    rows, tokenizers = [], {}
    for name, data in DEMO_ROWS.items():
        folder = demo / "world_models" / name
        if not (folder / CONFIG_FILE).is_file():
            raise ValueError(f"--reuse seed{seed}={demo}: {folder} holds no world model ({CONFIG_FILE}); finish the demo or drop --reuse")
        config = read_iwm_config(folder)
        real_only = config["mixing"]["real_ratio"] == 1.0
        if real_only != (data == "real"):
            raise ValueError(f"{folder / CONFIG_FILE}: mixing.real_ratio {config['mixing']['real_ratio']} does not fit the {data} rows")
        frame = load_iwm(folder).frame
        tokenizer = demo_tokenizer(demo, config["data"].get("tokenizer_weights_sha256"))
        if tokenizer is None:
            say(f"{demo}/world_models: no tokenizer folder holds {folder}'s tokenizer; the other {data} rows of seed {seed} cannot train")
        tokenizers[data] = tokenizer
        rows.append(Row(seed, frame, data, folder, runs / f"seed{seed}" / "reused" / f"{frame}-{data}", tokenizer, reused=True))
        say(f"seed {seed}: {frame}-{data} is {folder} (tokenizer {tokenizer})")
    if tokenizers["real"] is not None and tokenizers["real"] == tokenizers["real+cf"]:
        say(f"{demo}: optimistic and iwm share one tokenizer ({tokenizers['real']}), so its real+cf rows have a real-frames tokenizer")
    return rows, tokenizers


def plan(args: argparse.Namespace) -> list[Row]:
    """Every learned row, trained (tokenizers first) where it is missing or unfinished."""
    reuse = parse_reuse(args.reuse)
    unknown = sorted(set(reuse) - set(args.seeds))
    if unknown:
        raise ValueError(f"--reuse names seeds {unknown} that --seeds {args.seeds} does not hold")
    rows: list[Row] = []
    shared: dict[str, Path | None] = {}
    for seed in args.seeds:
        base = args.runs / f"seed{seed}"
        taken, demo_tokenizers = reused_rows(seed, reuse[seed], args.runs) if seed in reuse else ([], {})
        if args.shared_tokenizers and shared:
            demo_tokenizers = {**shared, **demo_tokenizers}
        given = {(r.frame, r.data): r for r in taken}
        for data in args.data_conditions:
            for frame in args.frames:
                if (frame, data) in given:
                    rows.append(given[(frame, data)])
                    continue
                own = frame if args.frame_tokenizers else "ego"
                name = TOKENIZER_OF[data] + ("-anchor" if own == "anchor" else "")
                if data in demo_tokenizers and not args.frame_tokenizers:
                    tokenizer = demo_tokenizers[data]
                else:
                    tokenizer = base / name
                    ensure_tokenizer(tokenizer, data, own, seed, args)
                row = Row(seed, frame, data, base / f"{frame}-{data}", base / f"{frame}-{data}", tokenizer)
                ensure_world_model(row, args)
                rows.append(row)
        if not shared:
            shared = {data: next(r.tokenizer for r in rows if r.seed == seed and r.data == data) for data in args.data_conditions}
    return rows


# -- the pool ----------------------------------------------------------------------------------


def limited_pool(rfb: DatasetStore, clips: int, runs: Path) -> DatasetStore:
    """The first ``clips`` failure clips of ``rfb`` and their safe originals, copied into ``runs/pool-first<clips>``."""
    failures = [e for e in rfb.entries() if e.get("role") == "failure"][:clips]
    out = runs / f"pool-first{clips}"
    by_id = {e["id"]: e for e in rfb.entries()}
    with DatasetStore.create(out, rfb.grid, f"{rfb.name}, first {clips} failure clips", rfb.config) as store:
        for failure in failures:
            for entry in (failure, by_id.get(failure.get("source_id", ""))):
                if entry is not None:
                    extra = {k: v for k, v in entry.items() if k not in (*REQUIRED_ENTRY_KEYS, "tags")}
                    store.add(rfb.load_clip(entry["id"]), entry["split"], extra)
    return DatasetStore.open(out)


# -- measurements, cached ----------------------------------------------------------------------


def cached(folder: Path, name: str, key: dict[str, Any], measure: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``measure()``, kept in ``folder/name`` with ``key`` under ``study_key`` and measured again when ``key`` changes."""
    path = folder / name
    if path.is_file():
        result = json.loads(path.read_text())
        if result.get("study_key") == key:
            return result
    result = {**measure(), "study_key": key}
    atomic_write_bytes(path, (json.dumps(result, indent=1) + "\n").encode())
    return result


def _pool_key(pool: DatasetStore) -> dict[str, Any]:
    """What an RFB result depends on besides the model: the pool's folder and the RFB configuration (the default one)."""
    return json.loads(json.dumps({"pool": str(Path(pool.root).resolve()), "rfb_config": RFBConfig().to_dict()}))


def row_key(row: Row, pool: DatasetStore) -> dict[str, Any]:
    return {"checkpoint": str(row.folder.resolve()), "checkpoint_step": _config(row.folder)["step"], **_pool_key(pool)}


class TokenizerCeiling:
    """The true future passed through a tokenizer (encode, decode) in ``frame``: what a perfect forecaster of its tokens scores."""

    def __init__(self, tokenizer: SceneTokenizer, pool: DatasetStore, frame: str, name: str) -> None:
        self.tokenizer, self.pool, self.frame, self.name = tokenizer.eval(), pool, frame, name
        self.oracle = OracleWorldModel(pool)

    @torch.no_grad()
    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        clip = self.pool.load_clip(history.clip_id)
        truth = imagination_in_frame(
            self.oracle.imagine(History.from_clip(clip), trajectories), clip.grid, trajectories, "anchor", self.frame
        )
        shape = truth.semantics.shape
        flat = (torch.from_numpy(np.ascontiguousarray(a.reshape(-1, *shape[2:]))) for a in (truth.semantics, truth.ego))
        class_logits, ego_logits = self.tokenizer.decode(self.tokenizer.encode(*flat)[0])
        return Imagination(class_ids(class_logits).to(torch.uint8).reshape(shape).numpy(), (ego_logits > 0).reshape(shape).numpy())


def ceiling_label(row: Row) -> str:
    """The tokenizer-ceiling row of ``row``'s tokenizer in ``row``'s frame (rows sharing both share the label)."""
    name = row.tokenizer.name if row.tokenizer else f"{row.key}'s tokenizer"
    return f"tokenizer ceiling: {name}, {row.frame} frame"


def measure_row(row: Row, pool: DatasetStore, runs: Path) -> dict[str, dict[str, Any]]:
    """``rfb`` (``adr1 rfb``'s result), ``probe`` and ``ceiling`` (the RFB of its tokenizer's ceiling in its frame) of ``row``.

    The ceiling depends on the tokenizer and the frame only, so rows sharing both share it (``runs/ceilings``)."""
    key = row_key(row, pool)
    say(f"benchmarking seed {row.seed} {row.key} ({row.folder})")
    model = load_iwm(row.folder, name=row.key)
    rfb = cached(row.cache, "rfb.json", key, lambda: {**run_rfb(model, pool), "model": row.key})
    found = cached(row.cache, "probe.json", key, lambda: command_probe(model, failure_pairs(pool), progress=True))
    sha = read_iwm_config(row.folder)["data"].get("tokenizer_weights_sha256")
    name = f"ceiling of {row.key}'s tokenizer"
    ceiling = cached(
        runs / "ceilings" / f"{str(sha)[:16]}-{row.frame}",
        "rfb_tokenizer_ceiling.json",
        {"tokenizer_weights_sha256": sha, "frame": row.frame, **_pool_key(pool)},
        lambda: {**run_rfb(TokenizerCeiling(model.tokenizer, pool, row.frame, name), pool), "model": name},
    )
    return {"rfb": rfb, "probe": found, "ceiling": ceiling}


def reference(name: str, pool: DatasetStore, runs: Path, baselines: Path | None) -> dict[str, dict[str, Any]]:
    """``rfb`` and ``probe`` of a non-learned model: its ``rfb.json`` from ``baselines`` where measured on ``pool``, else run here."""
    given = None if baselines is None else baselines / name / "rfb.json"
    key = {"model": name, **_pool_key(pool)}
    folder = runs / "references" / name
    rfb = json.loads(given.read_text()) if given is not None and given.is_file() else None
    if rfb is not None and {"pool": rfb["dataset"]["path"], "rfb_config": rfb["config"]} == _pool_key(pool):
        say(f"reference {name}: {given}")
    else:
        say(f"benchmarking reference {name}")
        rfb = cached(folder, "rfb.json", key, lambda: {**run_rfb(name, pool), "model": name})
    found = cached(
        folder, "probe.json", key, lambda: command_probe(load_world_model(name, data=pool, frame="ego"), failure_pairs(pool), progress=True)
    )
    return {"rfb": rfb, "probe": found}


# -- tables ------------------------------------------------------------------------------------


def _add(a: Any, b: Any) -> Any:
    if isinstance(a, dict):
        return {k: _add(a[k], b[k]) for k in a}
    if isinstance(a, list):
        return [x + y for x, y in zip(a, b, strict=True)]
    return a + b


COUNTED = tuple(key for _, key in RFB_HEADLINE)
"""The per-clip counts (``per_clip`` of ``rfb.json``) summed over seeds."""


def pooled(results: Sequence[dict[str, Any]], name: str) -> dict[str, Any]:
    """One RFB result of several (seeds): each clip they all scored with its counts summed over them.

    Headline numbers and ``intervals`` as :func:`adr1.benchmark.headline_intervals` gives them; the
    clips' safety penalties are not pooled (``None``: risk detection is left out). ``ValueError``
    for results of different frames or RFB configurations.
    """
    first = results[0]
    for r in results[1:]:
        if r["frame"] != first["frame"] or r["config"] != first["config"]:
            raise ValueError(f"{name}: the seeds' results differ in frame or RFB configuration; rerun them on one")
    by_id = [{c["id"]: c for c in r["per_clip"]} for r in results]
    per_clip = []
    for clip in first["per_clip"]:
        records = [clips[clip["id"]] for clips in by_id if clip["id"] in clips]
        if len(records) == len(results):
            summed = {key: functools.reduce(_add, (r[key] for r in records)) for key in COUNTED}
            per_clip.append({"id": clip["id"], "log": clip["log"], "failure_type": clip["failure_type"], **summed, "safety_penalty": None})
    intervals = headline_intervals(per_clip, float(first["config"].get("risk_threshold", 1.0)))
    return {
        "model": name,
        "frame": first["frame"],
        "config": first["config"],
        "per_clip": per_clip,
        "intervals": intervals,
        **{key: (intervals["failure"][key] or {}).get("value") for key in COUNTED},
    }


def _number(value: float | None, digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def rfb_table(rows: dict[str, dict[str, Any]]) -> str:
    """Failure-clip headline (with 95 % intervals) and risk detection of each labelled RFB result."""
    header = ["world model", *(f"{h} [95 % CI]" for h, _ in RFB_HEADLINE), "risk recall", "false alarm"]
    cells = []
    for label, r in rows.items():
        intervals = r["intervals"]["failure"]
        risk = r.get("risk", {})
        cells.append(
            [
                label,
                *(f"{_number(r[k])} {interval_text(intervals[k], digits=2)}" for _, k in RFB_HEADLINE),
                _number(risk.get("recall"), 1),
                _number(risk.get("false_alarm"), 1),
            ]
        )
    return Table(header, cells).to_markdown()


def type_table(rows: dict[str, dict[str, Any]]) -> str:
    """f-IoU / DAF of each labelled RFB result per failure type."""
    header = ["world model", *(f"{kind}: f-IoU / DAF" for kind in FAILURES)]
    cells = [
        [label, *(f"{_number(r['per_failure_type'][k]['f_iou'])} / {_number(r['per_failure_type'][k]['daf'])}" for k in FAILURES)]
        for label, r in rows.items()
    ]
    return Table(header, cells).to_markdown()


def difference_text(d: dict[str, Any] | None) -> str:
    """A paired difference (interval dict, points) as ``+1.23 [-0.40, +2.90]``, followed by ``noise`` when its interval holds 0."""
    if d is None:
        return "n/a"
    if d["low"] is None or d["high"] is None:
        return f"{d['value']:+.2f} (one log: no interval)"
    return f"{d['value']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}]" + (" noise" if verdict(d) == "noise" else "")


def difference_table(pairs: Sequence[Pair]) -> str:
    """One row per ``(label, A, B)``: A − B on their common failure clips for each headline metric."""
    header = ["A − B", "clips", *(f"{h} (points)" for h, _ in RFB_HEADLINE)]
    cells = []
    for label, a, b in pairs:
        c = compare_rfb(a, b, (a.get("model", "A"), b.get("model", "B")))["groups"]["failure"]
        cells.append([label, c["clips"], *(difference_text(c[k]) for _, k in RFB_HEADLINE)])
    return Table(header, cells).to_markdown()


Pair = tuple[str, dict[str, Any], dict[str, Any]]
"""``(label, A, B)``: two RFB results to compare, A − B."""


def comparisons(learned: dict[str, dict[str, Any]], references: dict[str, dict[str, Any]]) -> list[Pair]:
    """The study's pairs among ``learned`` (keyed ``<frame>-<data>``) and against the trivial ``references``."""
    out = []
    for frame in FRAMES:
        a, b = learned.get(f"{frame}-real+cf"), learned.get(f"{frame}-real")
        if a and b:
            out.append((f"IWM − optimistic, {frame}", a, b))
    for data in DATA:
        a, b = learned.get(f"ego-{data}"), learned.get(f"anchor-{data}")
        if a and b:
            out.append((f"ego − anchor, {data}", a, b))
    for key, result in learned.items():
        out += [(f"{key} − {name}", result, references[name]) for name in TRIVIAL if name in references]
    return out


def probe_cell(result: dict[str, Any], key: str, scale: float) -> str:
    value = result.get(key)
    if value is None:
        return "n/a"
    ci = result.get(f"{key}_ci")
    return f"{scale * value:.2f}" + (f" {interval_text(ci, scale, 2)}" if ci else "")


def probe_table(rows: dict[str, dict[str, Any]]) -> str:
    """The command probe (:data:`PROBE_FIELDS`) of each labelled model."""
    header = ["world model", "pairs", *(h for h, _, _ in PROBE_FIELDS)]
    cells = [[label, r["pairs"], *(probe_cell(r, k, s) for _, k, s in PROBE_FIELDS)] for label, r in rows.items()]
    return Table(header, cells).to_markdown()


def tokenizer_table(folders: dict[str, Path | None]) -> list[str]:
    """Each tokenizer's reconstruction of validation frames (its ``quality.json``) and what it was trained on."""
    lines = [
        "| rows | folder | steps | frame | counterfactual frames | mIoU | obstacles | dynamic | ego body | ego centroid error (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, folder in folders.items():
        if folder is None or not (folder / QUALITY_FILE).is_file():
            lines.append(f"| {label} | {folder or 'not found'} | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a |")
            continue
        q = json.loads((folder / QUALITY_FILE).read_text())
        config = read_tokenizer_config(folder)
        lines.append(
            f"| {label} | `{folder}` | {q['step']} | {config.get('data', {}).get('frame', 'anchor (before --frame)')} | "
            f"{_from_here(config.get('data', {}).get('counterfactual'))} | "
            f"{_number(q['miou'])} | {_number(q['obstacle_iou'])} | {_number(q['dynamic_iou'])} | {_number(q['ego_iou'])} | "
            f"{_number(q['ego_centroid_m'])} |"
        )
    return lines


def _last(records: Iterable[dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in records if r.get(key) is not None]
    return values[-1] if values else None


def training_table(rows: Sequence[Row]) -> list[str]:
    """Each learned row's run: budget, switches and its last training (and validation) record."""
    lines = [
        "| seed | row | folder | steps × batch | frame | prior | TAG | fidelity λ | real share | token accuracy | val token accuracy "
        "| fidelity (m²) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        config = read_iwm_config(row.folder)
        f, t = config["forecaster"], config["training"]
        records = [json.loads(line) for line in (row.folder / "metrics.jsonl").read_text().splitlines() if line.strip()]
        lines.append(
            f"| {row.seed} | {row.key} | `{row.folder}` | {config['step']} × {t['batch_size']} | "
            f"{f.get('frame', 'anchor (before --frame)')} | "
            f"{f.get('prior', 'none (before --prior)')} | {'on' if f['tag'] else 'off'} | {f['fidelity_weight']:g} | "
            f"{config['mixing']['real_ratio']:g} | {_number(_last(records, 'accuracy'), 3)} | "
            f"{_number(_last(records, 'val_accuracy'), 3)} | "
            f"{_number(_last(records, 'fidelity'))} |"
        )
    return lines


# -- the page ----------------------------------------------------------------------------------


def _from_here(path: str | None) -> str:
    """A recorded absolute path as seen from the working directory (the repository root), or ``none``."""
    if path is None:
        return "none"
    return f"`{_relative(Path(path), Path.cwd())}`"


def _relative(path: Path, base: Path) -> str:
    """``path`` as a link from a page in ``base``."""
    return path.resolve().relative_to(base.resolve()).as_posix() if path.resolve().is_relative_to(base.resolve()) else str(path)


def main(argv: list[str] | None = None) -> int:
    demo = DemoConfig()
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=Path, default=Path("runs/study"), help="folder of the study's runs and caches")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", nargs="+", choices=FRAMES, default=list(FRAMES), help="frames of the learned rows")
    parser.add_argument("--data-conditions", nargs="+", choices=DATA, default=list(DATA), help="training data of the learned rows")
    parser.add_argument("--data", type=Path, default=Path("runs/demo/data"), help="the real store (adr1 generate)")
    parser.add_argument("--counterfactual", type=Path, default=Path("runs/demo/counterfactual/train"), help="counterfactual training pool")
    parser.add_argument("--rfb", type=Path, default=Path("runs/demo/counterfactual/rfb"), help="the RFB pool")
    parser.add_argument("--baselines", type=Path, default=None, help="folder of <reference>/rfb.json (the demo's runs/demo/rfb)")
    parser.add_argument("--reuse", nargs="*", default=[], metavar="seed<S>=DEMO", help="take a demo folder's world models and tokenizers")
    parser.add_argument("--steps-tokenizer", type=int, default=demo.tokenizer_steps)
    parser.add_argument("--batch-tokenizer", type=int, default=demo.tokenizer_batch)
    parser.add_argument("--steps-world-model", type=int, default=demo.world_model_steps)
    parser.add_argument("--batch", type=int, default=demo.world_model_batch, help="clips per world-model step")
    parser.add_argument("--frame-tokenizers", action="store_true", help="train the anchor rows' tokenizers in the anchor frame")
    parser.add_argument(
        "--shared-tokenizers",
        action="store_true",
        help="every seed's forecasters use the first seed's tokenizers (the seeds then vary the forecaster only)",
    )
    parser.add_argument("--limit-clips", type=int, default=None, help="smoke test: only the first N failure clips and their originals")
    parser.add_argument("--out", type=Path, default=Path("docs/world_model_results.md"))
    parser.add_argument("--figures", type=Path, default=None, help="figures folder (default: world_model/ beside --out)")
    args = parser.parse_args(argv)
    try:  # a missing store, a bad --reuse folder, a run folder of other settings: one line naming it
        rfb = DatasetStore.open(args.rfb)
        pool = rfb if args.limit_clips is None else limited_pool(rfb, args.limit_clips, args.runs)
        rows = plan(args)
    except (OSError, ValueError) as err:
        parser.exit(2, f"{parser.prog}: error: {err}\n")
    measured = {(row.seed, row.key): measure_row(row, pool, args.runs) for row in rows}
    refs = {name: reference(name, pool, args.runs, args.baselines) for name in REFERENCES}
    ref_rfb = {name: r["rfb"] for name, r in refs.items()}
    first = next(iter(measured.values()))["rfb"] if measured else next(iter(ref_rfb.values()))
    lines = [
        "# The learned world models on the Risk Foreseeing Benchmark: frame × training data",
        "",
        f"Measured by `{command_line(__file__, argv)}` on the RFB pool `{pool.root}` ({first['failure_clips']} failure clips and "
        f"{first['safe_clips']} safe originals from {first['logs']} held-out logs)"
        + (f", **a smoke test: only the first {args.limit_clips} failure clips (`--limit-clips`)**" if args.limit_clips else "")
        + f". Scored in {first['frame']}-centred frames, headline on the failure clips, percent; every interval is a 95 % "
        "bootstrap interval resampled by log, and a paired difference whose interval holds 0 is written as noise. "
        f"Seeds {', '.join(map(str, args.seeds))}; budget {args.steps_tokenizer} tokenizer steps of {args.batch_tokenizer} frames and "
        f"{args.steps_world_model} world-model steps of {args.batch} clips (reused runs: their own budget, in the training table).",
        "",
        "Rows: the frame a learned model reads its history and imagines in (ego: per-frame ego-centred grids; anchor: the clip's "
        "anchor frame, its imagination warped into the ego frames to be scored) × its training data (real: real clips only, its "
        "tokenizer trained on real frames, no TAG, no fidelity: the optimistic baseline; real + cf: its tokenizer trained on real and "
        "counterfactual frames, the forecaster on 80:20 real:counterfactual draws with TAG and the fidelity loss: the IWM). "
        + (
            "Each frame has its own tokenizer (`--frame-tokenizers`)."
            if args.frame_tokenizers
            else "The tokenizer of a data condition is trained in the ego frame and shared by both frames: the anchor rows reuse "
            "the ego-trained tokenizer."
        )
        + (
            f" **The tokenizers are seed {args.seeds[0]}'s for every seed (`--shared-tokenizers`): the seeds vary the forecaster's "
            "initialisation and batches only.**"
            if args.shared_tokenizers and len(args.seeds) > 1
            else ""
        ),
    ]
    lines += [
        "",
        "Where each question is read: does the optimistic bias appear in the ego-centred frame (the ego, real row against "
        "warp-last and the IWM: `IWM − optimistic, ego`, and its path clearing and world change in the probe); does "
        "counterfactual synthesis remove it (`IWM − optimistic` in each frame, and the IWM rows' probe); does the anchor frame "
        "avoid it by construction (`ego − anchor` per data condition, and the anchor rows' probe: there the target does not "
        "depend on the command).",
    ]
    for seed in args.seeds:
        learned = {row.key: measured[(row.seed, row.key)]["rfb"] for row in rows if row.seed == seed}
        labelled = {f"{name} (non-learned)": r for name, r in ref_rfb.items()}
        labelled.update({row.label: measured[(row.seed, row.key)]["rfb"] for row in rows if row.seed == seed})
        labelled.update({ceiling_label(row): measured[(row.seed, row.key)]["ceiling"] for row in rows if row.seed == seed})
        lines += [
            "",
            f"## Seed {seed}",
            "",
            rfb_table(labelled),
            "",
            "Per failure type:",
            "",
            type_table(labelled),
            "",
            f"Paired differences A − B on the same failure clips, seed {seed}:",
            "",
            difference_table(comparisons(learned, ref_rfb)),
        ]
    if len(args.seeds) > 1:
        keys = list(dict.fromkeys(row.key for row in rows))
        pooled_rows = {key: pooled([measured[(s, key)]["rfb"] for s in args.seeds if (s, key) in measured], key) for key in keys}
        lines += [
            "",
            f"## Pooled over seeds {', '.join(map(str, args.seeds))}",
            "",
            "Each clip's counts summed over the seeds, then scored and resampled by log as above (the interval holds the logs' "
            "variation, not the seeds'; the per-seed tables show that). Risk detection is not pooled.",
            "",
            rfb_table({**{f"{name} (non-learned)": r for name, r in ref_rfb.items()}, **{LABELS[k]: r for k, r in pooled_rows.items()}}),
            "",
            difference_table(comparisons(pooled_rows, {name: pooled([r], name) for name, r in ref_rfb.items()})),
        ]
    probes = {f"{name} (non-learned)": r["probe"] for name, r in refs.items()}
    probes.update({f"seed {row.seed}, {row.key}": measured[(row.seed, row.key)]["probe"] for row in rows})
    if len(args.seeds) > 1:
        for key in sorted({row.key for row in rows}):
            records = [r for s in args.seeds if (s, key) in measured for r in measured[(s, key)]["probe"]["per_pair"]]
            probes[f"seeds pooled, {key}"] = summarize_probe(records)
    lines += [
        "",
        "## Does the command change the imagined world, and does the imagined ego follow it? (command probe)",
        "",
        "Each failure clip imagined twice from its history, under its unsafe trajectory and under its safe original's logged one "
        "(`adr1.benchmark.optimism`), measured in the anchor frame. Path clearing: the share of the obstacles a model puts in the "
        "unsafe path under the logged command that vanish once it is told to drive there. World change: the share of voxels whose "
        "class differs between the two commands (the world is non-reactive: truth 0). Ego: the imagined ego against the commanded "
        "stamp. Brackets: 95 % log-bootstrap intervals.",
        "",
        probe_table(probes),
    ]
    seed0 = [row for row in rows if row.seed == args.seeds[0]]
    figures = args.figures or args.out.parent / "world_model"
    if seed0:
        models = {row.label: load_iwm(row.folder, name=row.key) for row in seed0}
        say(f"drawing figures into {figures}")
        drawn = imagination_figures(pool, models, figures)
        lines += [
            "",
            f"## What each model imagines for the same unsafe trajectory (seed {args.seeds[0]})",
            "",
            "At the failure frame, in the anchor frame: the true counterfactual future (the world as logged, the ego re-stamped along "
            "the unsafe trajectory), then each learned row's imagination for that trajectory (GIFs of all six future frames beside "
            "each PNG).",
            "",
        ]
        lines += [f"![{f.stem}]({_relative(f, args.out.parent)})" for f in drawn if f.suffix == ".png"]
    users: dict[Path | None, list[str]] = {}
    for row in rows:
        users.setdefault(row.tokenizer, []).append(f"seed {row.seed} {row.key}")
    tokenizers = {", ".join(names): folder for folder, names in users.items()}
    lines += [
        "",
        "## What each tokenizer can reconstruct",
        "",
        "Validation frames encoded and decoded (the tokenizer's `quality.json`), IoU in percent; the RFB of this ceiling "
        "(the true future encoded and decoded, in the row's frame) is the `tokenizer ceiling` row of each seed's table. "
        "This bounds every learned row: a forecaster can only imagine what the decoder can draw.",
        "",
        *tokenizer_table(tokenizers),
        "",
        "## Training",
        "",
        *training_table(rows),
    ]
    kept = marked(args.out.read_text(encoding="utf-8"), READING) if args.out.is_file() else None
    lines += ["", "## Reading", "", READING[0] + (PLACEHOLDER if kept is None else kept) + READING[1]]
    write_report(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
