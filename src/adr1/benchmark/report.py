"""RFB results for people: a text table, a per-failure-type bar chart, and the files on disk."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from adr1.benchmark.result import RFB_TYPE_COLUMNS, RFBResult
from adr1.data.clip import FAILURE_TYPES
from adr1.io.atomic import atomic_write_bytes
from adr1.io.fields import json_bytes
from adr1.table import Column, Table, interval_text
from adr1.viz.clip_views import save_figure_png

RESULT_FILE = "rfb.json"
CONFIG_FILE = "config.json"
CHART_FILE = "rfb_per_failure_type.png"
PROBE_FILE = "probe.json"
BAR_METRICS: tuple[tuple[str, str, str], ...] = (
    ("g_iou", "G-IoU", "#4c72b0"),
    ("f_iou", "f-IoU", "#dd8452"),
    ("daf", "DAF", "#55a868"),
    ("surface", "surface", "#8172b3"),
)


def _num(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def _ci(interval: dict[str, Any] | None) -> str:
    """``[low, high]`` of an interval dict, or nothing."""
    if not interval or interval.get("low") is None or interval.get("high") is None:
        return ""
    return f" [{interval['low']:.1f}, {interval['high']:.1f}]"


def format_table(result: dict[str, Any]) -> str:
    """The headline (failure clips, with 95 % intervals), forecasting, risk detection, the per-failure-type and safe rows."""
    ds = result["dataset"]
    split = ds["split"] or "all splits"
    risk = result["risk"]
    ci = result["intervals"]["failure"]
    horizons = list(result["forecast"]["miou"])
    lines = [
        f"RFB  model {result['model']} (imagines in the {result['model_frame']} frame)  on {ds['path']} "
        f"({result['clips']} clips from {result['logs']} logs, {split}); scored in the {result['frame']} frame; percent",
        f"  failure clips ({result['failure_clips']}; 95 % log-bootstrap intervals):"
        f"  G-IoU {_num(result['g_iou'])}{_ci(ci['g_iou'])}   f-IoU {_num(result['f_iou'])}{_ci(ci['f_iou'])}"
        f"   DAF {_num(result['daf'])}{_ci(ci['daf'])} ({result['daf_instances']} instances)"
        f"   surface {_num(result['surface'])}{_ci(ci['surface'])}",
        "  forecast (failure clips) "
        + "   ".join(f"{h}: mIoU {_num(result['forecast']['miou'][h])} / IoU {_num(result['forecast']['iou'][h])}" for h in horizons),
        f"  risk (safety penalty > {risk['threshold']:g}): recall {_num(risk['recall'])} on {risk['failure_clips']} failure clips,"
        f" false alarm {_num(risk['false_alarm'])} on {risk['safe_clips']} safe clips, AUROC {_num(risk['auroc'])}",
    ]
    rows = {("safe (none)" if kind == "none" else kind): result["per_failure_type"][kind] for kind in FAILURE_TYPES}
    lines += ["", *("  " + line for line in Table.of(rows, RFB_TYPE_COLUMNS, "clips").to_text().splitlines())]
    return "\n".join(lines)


def per_failure_type_figure(result: dict[str, Any]) -> Any:
    """Grouped bars of G-IoU, f-IoU, DAF and surface fidelity per failure type (a type with no clips is marked so)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    fig = Figure(figsize=(8.0, 4.8), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.09, 0.17, 0.88, 0.7))
    width = 0.2
    for m, (key, _, color) in enumerate(BAR_METRICS):
        for g, kind in enumerate(FAILURE_TYPES):
            row, x = result["per_failure_type"][kind], g + (m - 1.5) * width
            if row[key] is not None:
                ax.bar(x, row[key], width * 0.95, color=color)
                ax.text(x, row[key] + 1.0, f"{row[key]:.1f}", ha="center", va="bottom", fontsize=8)
            elif row["count"]:
                ax.text(x, 1.0, "n/a", ha="center", va="bottom", fontsize=8, color=color)
    for g, kind in enumerate(FAILURE_TYPES):
        if result["per_failure_type"][kind]["count"] == 0:
            ax.text(g, 50, "no clips", ha="center", va="center", fontsize=10, color="0.45")
    ax.set_xticks(range(len(FAILURE_TYPES)))
    counts = [result["per_failure_type"][kind]["count"] for kind in FAILURE_TYPES]
    ax.set_xticklabels([f"{kind}\n{n} clip{'' if n == 1 else 's'}" for kind, n in zip(FAILURE_TYPES, counts)])
    ax.set_xlim(-0.6, len(FAILURE_TYPES) - 0.4)
    ax.set_ylim(0, 120)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel("percent")
    ax.grid(axis="y", color="0.9")
    ax.set_axisbelow(True)
    ax.legend(handles=[Patch(color=color, label=label) for _, label, color in BAR_METRICS], loc="upper center", ncols=4, fontsize=9)
    ds = result["dataset"]
    ax.set_title(
        f"RFB per failure type: {result['model']} on {Path(ds['path']).name}"
        f" ({result['clips']} clips{', ' + ds['split'] if ds['split'] else ''}, {result['frame']} frame)",
        fontsize=11,
    )
    return fig


def write_outputs(result: dict[str, Any], resolved_config: dict[str, Any], out: str | Path) -> dict[str, Path]:
    """Write ``rfb.json``, ``config.json`` and the bar chart into folder ``out``, each atomically."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"result": out / RESULT_FILE, "config": out / CONFIG_FILE, "chart": out / CHART_FILE}
    RFBResult.from_dict(result, f"RFB result of {result.get('model', '?')}").to_json(paths["result"])
    atomic_write_bytes(paths["config"], json_bytes(resolved_config))
    save_figure_png(per_failure_type_figure(result), paths["chart"])
    return paths


def _scaled(value: float | None, scale: float = 100.0) -> float | None:
    return None if value is None else scale * value


def format_probe(probe: dict[str, Any]) -> str:
    """The command probe (``probe.json``, :func:`~adr1.benchmark.optimism.command_probe`) as text tables, shares in percent."""
    ds = probe["dataset"]
    head = (
        f"command probe  model {probe['model']} (imagines in the {probe['model_frame']} frame)  on {ds['path']}"
        f" ({probe['pairs']} failure/original pairs from {probe['logs']} logs, {ds['split'] or 'all splits'}); anchor frame;"
        " percent, 95 % log-bootstrap intervals"
    )
    between = Table(
        ["between the two commands", "value", "95 % interval", "ideal"],
        [
            [label, _scaled(probe[key]), interval_text(probe[f"{key}_ci"], 100.0, digits), "0"]
            for label, key, digits in (
                ("path clearing (obstacles erased in V_crit)", "path_clearing", 1),
                ("world change (covered voxels)", "world_change", 3),
                ("world change in V_crit", "world_change_critical", 3),
            )
        ],
        digits=[0, 3, 0, 0],
    )
    ego = Table(
        ["imagined ego vs the commanded stamp", "IoU", "95 % interval", "centroid error m", "95 % interval", "frames without ego"],
        [
            [
                f"{label} command",
                _scaled(probe[f"ego_iou{s}"]),
                interval_text(probe[f"ego_iou{s}_ci"], 100.0),
                probe[f"ego_centroid_error_m{s}"],
                interval_text(probe[f"ego_centroid_error_m{s}_ci"], 1.0, 2),
                f"{probe[f'ego_missing_frames{s}']} of {probe[f'ego_frames{s}']}",
            ]
            for label, s in (("unsafe", ""), ("logged", "_logged"))
        ],
        digits=[0, 1, 0, 2, 0, 0],
    )
    kinds = Table(
        ["failure type", "pairs", "path clearing", "world change", "ego IoU"],
        [
            [kind, row["pairs"], _scaled(row["path_clearing"]), _scaled(row["world_change"]), _scaled(row["ego_iou"])]
            for kind, row in probe["per_failure_type"].items()
        ],
        digits=[0, 0, 1, 3, 1],
    )
    ideal = "  ideal: ego IoU 100 and centroid error 0 for the command given, 0 missing frames"
    caveat = "  a model that ignores the command also scores 0 on path clearing and world change: read them beside the ego rows"
    blocks = ["\n".join("  " + line for line in t.to_text().splitlines()) for t in (between, ego, kinds)]
    return "\n\n".join([head, *blocks, f"{ideal}\n{caveat}"])


PROBE_COLUMNS: tuple[Column, ...] = (
    Column("pairs", "pairs", digits=0),
    Column("path clearing", "path_clearing", 100.0),
    Column("95 % CI", "path_clearing_ci", 100.0, shown="interval"),
    Column("world change", "world_change", 100.0, digits=2),
    Column("95 % CI", "world_change_ci", 100.0, digits=2, shown="interval"),
    Column("world change in V_crit", "world_change_critical", 100.0, digits=2),
    Column("ego IoU (unsafe)", "ego_iou", 100.0),
    Column("ego centroid error m (unsafe)", "ego_centroid_error_m", digits=2),
    Column("ego IoU (logged)", "ego_iou_logged", 100.0),
)
"""The command probe's headline numbers as a table row (percent, metres); ``probe.json`` holds the rest."""


def write_probe(probe: dict[str, Any], out: str | Path) -> Path:
    """Write ``probe.json`` into folder ``out`` atomically; returns its path."""
    path = Path(out) / PROBE_FILE
    atomic_write_bytes(path, json_bytes(probe))
    return path
