"""The scripts under benchmarks/: each imports, and their tables and marker splices work on tiny hand-made results.

Nothing here runs a benchmark; the results are built by :mod:`helpers.results` with numbers chosen so
that each cell can be read off by hand.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from adr1.benchmark import compare_rfb
from adr1.benchmark.checks import planner_checks, rfb_checks
from adr1.planning.pdm_summary import compare_pdm
from helpers.benchmarks import SCRIPTS, load
from helpers.results import pdm_result, pdm_row, rfb_clip, rfb_result

MARKERS = ("<!-- x:begin -->", "<!-- x:end -->")


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_imports_and_has_a_main_or_helpers(name: str) -> None:
    module = load(name)
    assert callable(getattr(module, "main", None)) or name in ("report", "timing")


def test_splice_replaces_only_the_marked_block_and_marked_reads_it() -> None:
    report = load("report")
    text = f"# page\nbefore\n{MARKERS[0]}\nold\n{MARKERS[1]}\nafter\n"
    spliced = report.splice(text, MARKERS, "\nnew\n")
    assert spliced == f"# page\nbefore\n{MARKERS[0]}\nnew\n{MARKERS[1]}\nafter\n"
    assert report.marked(spliced, MARKERS) == "\nnew\n"
    assert report.marked("no markers", MARKERS) is None
    assert report.marked(f"{MARKERS[1]} then {MARKERS[0]}", MARKERS) is None
    with pytest.raises(ValueError, match=r"doc.md: no <!-- x:begin --> ... <!-- x:end --> block"):
        report.splice("no markers", MARKERS, "x", "doc.md")


def _pdm(planner: str, pdms: float, collide_every: int = 0) -> dict:
    """Four scenarios on two logs, all with PDMS ``pdms``; every ``collide_every``-th one collides."""
    rows = {f"s{i}": pdm_row(pdms, f"log{i % 2}", collision=bool(collide_every) and i % collide_every == 0) for i in range(4)}
    return pdm_result(planner, rows)


def _rfb(model: str, hits: list[int], **headline: float) -> dict:
    clips = [("f1", "log-a", "static"), ("f2", "log-b", "dynamic"), ("s1", "log-c", "none")]
    return rfb_result(model, [rfb_clip(c, log, kind, n) for (c, log, kind), n in zip(clips, hits)], **headline)


def _results() -> dict:
    """A results.json of the demo's shape: two RFB models, three planners, one refinement."""
    rfb = {
        "optimistic": _rfb("optimistic", [1, 1, 0], f_iou=10.0, daf=5.0, g_iou=20.0),
        "iwm": _rfb("iwm", [3, 2, 0], f_iou=25.0, daf=10.0, g_iou=21.0),
    }
    full = {
        "constant-velocity": _pdm("constant-velocity", 0.25, collide_every=2),
        "expert": _pdm("expert", 1.0),
        "dit-ddim": _pdm("dit-ddim", 0.5, collide_every=2),
        "dit-ddim+iwm": _pdm("dit-ddim+iwm", 0.75),
        "dit-ddim+null": _pdm("dit-ddim+null", 0.5),
    }
    pdm = {name: {k: v for k, v in r.items() if k != "per_scenario"} for name, r in full.items()}
    comparisons = [compare_pdm(full[f"dit-ddim+{v}"], full["dit-ddim"], f"dit-ddim+{v}", "dit-ddim") for v in ("iwm", "null")]
    return {
        "seed": 0,
        "stages": {"world": 60.0, "results": 60.0},
        "config": {
            "logs": 3,
            "test_logs": 2,
            "tokenizer_steps": 1,
            "tokenizer_batch": 2,
            "world_model_steps": 2,
            "world_model_batch": 4,
            "policy_steps": 5,
            "refine_steps": 6,
            "refine_batch": 7,
            "refine_group": 8,
            "short_refine_steps": 3,
            "short_refine_batch": 2,
            "short_refine_group": 4,
            "refine_scenarios": "curated",
        },
        "rfb": {n: {k: v for k, v in r.items() if k != "per_clip"} for n, r in rfb.items()},
        "rfb_comparisons": [compare_rfb(rfb["iwm"], rfb["optimistic"], ("iwm", "optimistic"))],
        "pdm": pdm,
        "pdm_uncurated": {n: pdm[n] for n in ("constant-velocity", "expert")},
        "pdm_comparisons": comparisons,
        "refinements": {
            "dit-ddim+iwm": {
                "steps": 6,
                "batch_size": 7,
                "group": 8,
                "deterministic_pdms_first": 0.5,
                "deterministic_pdms_last": 0.75,
                "sampled_pdms_last": 0.25,
                "anchor_entropy_last": None,
                "alignment": {"collision_recall": 0.5, "offroad_recall": 1.0, "collision_false_alarms": 0.0, "spearman": 0.25},
            }
        },
        "bars": rfb_checks(rfb["optimistic"], rfb["iwm"]) + planner_checks(comparisons, pdm, ["dit-ddim"], ["dit-ddim+null"]),
    }


def test_main_results_page_holds_the_numbers_and_keeps_the_reading(tmp_path: Path) -> None:
    main_results = load("main_results")
    out = tmp_path / "results.md"
    first = main_results.page(_results(), Path("runs/demo"), "python benchmarks/main_results.py", main_results.reading(out))
    assert "(to be written by whoever reads these numbers)" in first
    rows = first.splitlines()
    # NC DAC TTC C EP (×100), PDMS, its interval (one value on every resample), collision %, scenarios, logs
    assert "| expert | 100.0 | 100.0 | 100.0 | 100.0 | 100.0 | **100.0** | [100.0, 100.0] | **0.0** | 4 | 2 |" in rows
    assert "| dit-ddim+iwm − dit-ddim | 4 | 2 | +25.0 | [25.0, 25.0] | -50.0 | [-100.0, 0.0] |" in rows
    # f-IoU 25 / 10 = 2.5 >= 2, DAF 10 / 5 = 2 >= 1.5, G-IoU +1; the refinement's interval lies above 0 and it collides less
    assert "| IWM f-IoU >= 2x optimistic | 2.50 | n/a | yes |" in rows
    assert "| IWM G-IoU not below optimistic | 1.00 | n/a | yes |" in rows
    assert any(r.startswith("| dit-ddim+iwm beats its IL start dit-ddim") and r.endswith("| 25.00 | [25.0, 25.0] | yes |") for r in rows)
    # the null control ties its IL start on every scenario: its interval is [0, 0], not above 0, so the check is met
    assert any(r.startswith("| null control dit-ddim+null does not beat") and r.endswith("| 0.00 | [0.0, 0.0] | yes |") for r in rows)
    # the refinement's log: steps, B, G, det. PDMS first and last 10, sampled, entropy, recalls, false alarms, Spearman
    assert "| dit-ddim+iwm | 6 | 7 | 8 | 50.0 | 75.0 | 25.0 | n/a | 50 | 100 | 0 | 0.25 |" in rows
    # paired f-IoU on the failure clips: (3 + 2) / 20 - (1 + 1) / 20 = 15 points; resampling log a twice gives
    # 6 / 20 - 2 / 20 = 20 points, log b twice 4 / 20 - 2 / 20 = 10 points
    assert any(r.startswith("| iwm − optimistic | 2 | n/a | n/a | +15.0 | [10.0, 20.0] |") for r in rows)
    written = first.replace(main_results.PLACEHOLDER, "\nWe read these numbers so.\n")
    out.write_text(written)
    again = main_results.page(_results(), Path("runs/demo"), "python benchmarks/main_results.py", main_results.reading(out))
    assert again == written


def test_refine_ablation_tables_one_row_per_refinement() -> None:
    refine_ablation = load("refine_ablation")
    pdm = {name: _pdm(name, 0.5) for name in (*refine_ablation.BASELINES, "p")}
    pdm.update({f"p+{c}": _pdm(c, 0.75) for c in refine_ablation.CRITICS + refine_ablation.ABLATIONS})
    lines = "\n".join(refine_ablation.tables(pdm, ("p",))).splitlines()
    assert "| p (IL) | 100.0 | 100.0 | 100.0 | 100.0 | 50.0 | 50.0 | [50.0, 50.0] | **0.0** | 4 | 2 |" in lines
    assert sum(line.startswith("| p + GRPO, critic ") for line in lines) == len(refine_ablation.CRITICS)
    assert "| without safety | 100.0 | 100.0 | 100.0 | 100.0 | 75.0 | **75.0** | [75.0, 75.0] | **0.0** | 4 | 2 |" in lines


def test_curated_split_tables_put_both_splits_side_by_side() -> None:
    curated_split = load("curated_split")
    names = list(curated_split.NAVSIM_NAVTEST)
    results = {
        (n, split): _pdm(n, 0.25 * (k + 1) if split == "test" else 0.2 * (k + 1))
        for k, n in enumerate(names)
        for split in curated_split.SPLITS.values()
    }
    rows = curated_split.planner_table(results, names).splitlines()
    assert rows[2] == (
        "| constant velocity | 20.6 | 25.0 | [25.0, 25.0] | **0.0** | 100.0 | 100.0 | 100.0 | 100.0 | 25.0 "
        "| 20.0 | [20.0, 20.0] | **0.0** |"
    )
    paired = curated_split.paired_table(results, [("ego-mlp", "constant-velocity")]).splitlines()
    assert paired[2] == "| ego-status MLP − constant velocity | +25.0 | [25.0, 25.0] | +20.0 | [20.0, 20.0] |"


def test_rfb_reference_tables_every_model_in_both_frames() -> None:
    rfb_reference = load("rfb_reference")
    results = {
        (frame, model): _rfb(model, [k, k, 0], f_iou=float(10 * k))
        for frame in rfb_reference.FRAMES
        for k, model in enumerate(rfb_reference.MODELS)
    }
    lines = rfb_reference.tables(results, "pool", "python benchmarks/rfb_reference.py", "Machine: test.", 1.0)
    text = "\n".join(lines)
    assert "3 clips from 3 logs — 2 failure clips (0 offroad, 1 static, 1 dynamic) and 1 safe originals" in text
    # warp-last (k = 1): f-IoU 10 and 1 hit of 10 on each failure clip, so every resample of their logs gives 10 %;
    # copy-last (k = 0) has none, so their paired difference is 10 points on every resample
    assert "| warp-last, ego | n/a | n/a | 10.0 | [10.0, 10.0] |" in text
    assert "| warp-last − copy-last, ego | 2 | n/a | n/a | +10.0 | [10.0, 10.0] |" in text
    assert text.count("\n| ") >= 4 * len(results)


def test_world_model_study_pools_seeds_clip_by_clip_and_calls_a_difference_holding_0_noise() -> None:
    study = load("world_model_study")
    # f-IoU hits of 10 per failure clip: seed 0 scores f1 1 and f2 3, seed 1 the reverse, so pooled each clip holds 4 of 20
    pooled = study.pooled([_rfb("ego-real", [1, 3, 0]), _rfb("ego-real", [3, 1, 0])], "ego-real, seeds pooled")
    assert [(c["id"], c["f_iou"]) for c in pooled["per_clip"]] == [
        ("f1", {"intersection": 4, "union": 20}),
        ("f2", {"intersection": 4, "union": 20}),
        ("s1", {"intersection": 0, "union": 20}),
    ]
    assert pooled["f_iou"] == pytest.approx(20.0)
    copy_last = study.pooled([_rfb("copy-last", [0, 0, 0])], "copy-last")
    # 20 % on every resample of the two failure logs against 0 %: the difference is 20 points, its interval [20, 20]
    table = study.difference_table([("ego-real − copy-last", pooled, copy_last)])
    assert "| ego-real − copy-last | 2 | n/a | +20.00 [+20.00, +20.00] | n/a | n/a |" in table
    assert study.difference_text({"value": 1.5, "low": -0.5, "high": 3.0}) == "+1.50 [-0.50, +3.00] noise"
    assert study.difference_text({"value": 1.5, "low": 0.5, "high": 3.0}) == "+1.50 [+0.50, +3.00]"
    learned = dict.fromkeys(("ego-real", "ego-real+cf", "anchor-real", "anchor-real+cf"), pooled)
    labels = [label for label, _, _ in study.comparisons(learned, {"copy-last": copy_last})]
    assert labels[:4] == ["IWM − optimistic, ego", "IWM − optimistic, anchor", "ego − anchor, real", "ego − anchor, real+cf"]
    assert labels[4:] == [f"{key} − copy-last" for key in learned]


def test_probe_reference_tables_each_row_with_its_intervals() -> None:
    from adr1.benchmark.optimism import COUNT_KEYS, summarize_probe

    probe_reference = load("probe_reference")
    ego = {"ego_intersection": 10, "ego_union": 10, "ego_frames": 6, "ego_located_frames": 6}
    records = [
        {"log": log, "failure_type": "static", **dict.fromkeys(COUNT_KEYS, 0), "world_changed": 1, "world_compared": 100}
        | ego
        | {f"{k}_logged": v for k, v in ego.items()}
        for log in ("a", "b")
    ]
    results = {("warp-last", "ego"): summarize_probe(records)}
    text = "\n".join(probe_reference.tables(results, "pool", "python benchmarks/probe_reference.py", "Machine: test.", 1.0))
    assert "Pool `pool`: 2 failure/original pairs (2 static) from 2 logs." in text
    # 1 changed voxel of 100 in either log; nothing in V_crit or in the path, so those are n/a
    assert "| warp-last | ego | n/a | 1.000 [1.000, 1.000] | n/a | 100.0 [100.0, 100.0] | 100.0 [100.0, 100.0] |" in text
    assert "| 0.00 [0.00, 0.00] | 0.00 [0.00, 0.00] | 0 / 0 of 12 |\n\nMachine: test. The 1 runs took 1 s." in text
