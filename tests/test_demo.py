"""``adr1 demo`` end to end at its minimal configuration, its resume and its refusals."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from html import escape as html_escape

import pytest

from adr1.benchmark.result import RFBResult
from adr1.cli import main
from adr1.data.store import DatasetStore
from adr1.demo.config import DemoConfig
from adr1.demo.folder import DemoError
from adr1.demo.pipeline import STAGES, run_demo
from adr1.demo.warning_rules import result_warnings
from adr1.planning.evaluation_result import PDMEvaluation
from adr1.provenance import provenance


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--minimal", "--seed", "3", "--out", str(out), "--quiet"]) == 0
    return out


def test_every_stage_runs_and_the_report_opens_from_a_copied_index_html_alone(demo_dir, tmp_path):
    state = json.loads((demo_dir / "demo.json").read_text())
    assert list(state["stages"]) == list(STAGES)
    copy = tmp_path / "index.html"
    shutil.copy(demo_dir / "index.html", copy)
    html = copy.read_text()
    for needle in ("Risk Foreseeing Benchmark", "per failure type", "PDM score", "diffusion-drive+iwm", "dit-ddim+oracle", "git commit"):
        assert needle in html
    sources = [part.split('"', 1)[0] for part in html.split('src="')[1:]]
    assert sources and all(src.startswith(("data:image/png;base64,", "data:image/gif;base64,")) for src in sources)
    assert all(href.startswith("#") for href in (part.split('"', 1)[0] for part in html.split('href="')[1:]))
    # the pictures added for issue 15: tokenizer reconstructions, both world models on one plot, every critic of a planner on one
    for picture in ("tokenizer", "world_models.png", "grpo-diffusion-drive.png", "grpo-dit-ddim.png"):
        assert (demo_dir / "pictures" / picture).exists(), picture


def test_the_report_shows_its_warnings(demo_dir):
    results = json.loads((demo_dir / "results.json").read_text())
    assert results["warnings"] == result_warnings(results)
    # two training steps make a world model far worse than warp-last, which keeps the ground exact
    assert ("below-reference", "iwm") in {(w["rule"], w["row"]) for w in results["warnings"]}
    html = (demo_dir / "index.html").read_text()
    box = html[html.index('<div class="warnings"') : html.index('<nav class="toc"')]
    assert f"Warnings ({len(results['warnings'])})" in box
    assert all(html_escape(w["message"]) in box for w in results["warnings"])


def test_results_and_every_checkpoint_say_what_made_them(demo_dir):
    results = json.loads((demo_dir / "results.json").read_text())
    assert results["provenance"] == json.loads(json.dumps(provenance()))
    for folder in ("world_models/tokenizer", "world_models/iwm", "policies/dit-ddim", "refined/diffusion-drive-iwm"):
        assert json.loads((demo_dir / folder / "config.json").read_text())["provenance"] == results["provenance"], folder
    if "val" in DatasetStore.open(demo_dir / "data").splits():
        last = json.loads((demo_dir / "world_models" / "iwm" / "metrics.jsonl").read_text().splitlines()[-1])
        assert {"val_total", "val_accuracy"} <= set(last)


def test_results_json_holds_every_rfb_and_pdm_row(demo_dir):
    results = json.loads((demo_dir / "results.json").read_text())
    assert set(results["rfb"]) == {"copy-last", "warp-last", "constant-velocity", "oracle", "optimistic", "iwm"}
    assert all(r["frame"] == "ego" and r["headline"] == "failure clips" and "failure" in r["intervals"] for r in results["rfb"].values())
    assert {(c["a"], c["b"]) for c in results["rfb_comparisons"]} >= {("iwm", "optimistic"), ("iwm", "copy-last")}
    assert set(results["pdm"]) == {
        "constant-velocity",
        "rule-based",
        "expert",
        "ego-mlp",
        "diffusion-drive",
        "dit-ddim",
        "diffusion-drive+iwm",
        "diffusion-drive+null",
        "dit-ddim+oracle",
    }
    assert results["rfb"]["oracle"]["f_iou"] == pytest.approx(100.0)
    assert all(0.0 <= row["pdms"] <= 1.0 for row in results["pdm"].values())
    assert results["seed"] == 3 and results["config"] == DemoConfig.minimal().to_dict()
    assert {b["check"] for b in results["bars"]} >= {
        "IWM f-IoU >= 2x optimistic",
        "diffusion-drive+iwm beats its IL start diffusion-drive (paired PDMS interval above 0) with fewer collisions",
        "null control diffusion-drive+null does not beat its IL start diffusion-drive (paired PDMS interval not above 0)",
    }
    paired = {(c["a"], c["b"]): c for c in results["pdm_comparisons"]}
    assert set(paired) == {
        ("diffusion-drive+iwm", "diffusion-drive"),
        ("diffusion-drive+null", "diffusion-drive"),
        ("dit-ddim+oracle", "dit-ddim"),
    }
    # every refinement's log is summarised: its budget, the judge's view of its train plans, its critic's alignment
    assert set(results["refinements"]) == {"diffusion-drive+iwm", "diffusion-drive+null", "dit-ddim+oracle"}
    assert all(r["steps"] == 1 and r["group"] == 2 and "collision_recall" in r["alignment"] for r in results["refinements"].values())
    for c in paired.values():
        d = c["difference"]["pdms"]
        assert c["scenarios"] == results["pdm"][c["b"]]["scenarios"]
        assert (d["low"] is None) == (c["logs"] < 2)  # one test log: no interval, so no check can be met
        assert d["low"] is None or d["low"] <= d["value"] <= d["high"]
    assert all("intervals" in row and row["logs"] >= 1 for row in results["pdm"].values())
    assert set(results["pdm_uncurated"]) == {"constant-velocity", "ego-mlp", "rule-based", "expert"}
    assert all(not row["curated"] for row in results["pdm_uncurated"].values())
    curated = results["pdm"]["expert"]
    # The minimal demo's one test log: either NAVSIM's rule keeps some of its windows, or the report says it did not.
    assert curated["curated"] or "keeps none" in curated["curation"]["note"]


def test_results_json_values_agree_with_the_result_files_and_the_report(demo_dir):
    results = json.loads((demo_dir / "results.json").read_text())
    for table in ("pdm", "pdm_uncurated"):
        rows = results[table]
        assert rows["expert"]["pdms"] >= rows["constant-velocity"]["pdms"], table
        for row in rows.values():
            iv = row["intervals"]["pdms"]
            assert iv["value"] == pytest.approx(row["pdms"]) and (iv["low"] is None or iv["low"] <= iv["value"] <= iv["high"])
    expert = PDMEvaluation.from_json(demo_dir / "pdm" / "expert" / "pdm.json")
    scores = [r["pdms"] for r in expert.per_scenario.values()]
    assert expert.scenarios == len(scores) == results["pdm"]["expert"]["scenarios"]
    assert results["pdm"]["expert"]["pdms"] == pytest.approx(sum(scores) / len(scores))
    rfb = results["rfb"]
    assert RFBResult.from_json(demo_dir / "rfb" / "oracle" / "rfb.json").g_iou == pytest.approx(100.0)
    assert rfb["copy-last"]["f_iou"] <= rfb["oracle"]["f_iou"]
    assert all(r["intervals"]["failure"]["clips"] == r["failure_clips"] for r in rfb.values())
    checks = {b["check"]: b for b in results["bars"]}
    ratio = checks["IWM f-IoU >= 2x optimistic"]
    if rfb["optimistic"]["f_iou"]:
        assert ratio["value"] == pytest.approx(rfb["iwm"]["f_iou"] / rfb["optimistic"]["f_iou"])
    assert ratio["met"] == (ratio["value"] is not None and ratio["value"] >= 2)
    for c in results["pdm_comparisons"]:
        d = c["difference"]["pdms"]
        if c["a"].endswith("+null"):  # the null control's check is met when it does not beat its IL start
            check = next(b for b in results["bars"] if b["check"].startswith(f"null control {c['a']} does not beat"))
            assert check["met"] == (d["low"] is not None and not d["low"] > 0)
            continue
        check = next(b for b in results["bars"] if b["check"].startswith(f"{c['a']} beats"))
        assert check["value"] == pytest.approx(100 * d["value"])
        fewer = results["pdm"][c["a"]]["collision_rate"] < results["pdm"][c["b"]]["collision_rate"]
        assert check["met"] == (d["low"] is not None and d["low"] > 0 and fewer)
    html = (demo_dir / "index.html").read_text()
    assert f"{100 * results['pdm']['expert']['pdms']:.1f}" in html and f"{rfb['iwm']['g_iou']:.1f}" in html


def test_a_rerun_skips_finished_stages_and_other_settings_are_refused(demo_dir):
    said: list[str] = []
    run_demo(demo_dir, seed=3, config=DemoConfig.minimal(), progress=False, say=said.append)
    assert all("done in an earlier run" in line for line in said)
    with pytest.raises(DemoError, match="'seed'"):
        run_demo(demo_dir, seed=4, config=DemoConfig.minimal(), progress=False, say=said.append)
    with pytest.raises(DemoError, match=r"\['refine'\].*refine_steps"):
        run_demo(demo_dir, seed=3, config=replace(DemoConfig.minimal(), refine_steps=2), progress=False, say=said.append)


def test_a_minimal_folder_rerun_without_minimal_says_what_the_folder_holds(demo_dir, capsys):
    with pytest.raises(
        DemoError, match=r"made by `adr1 demo --minimal` \(preset minimal\), this run asks for preset main; rerun with --minimal"
    ):
        run_demo(demo_dir, seed=3, config=DemoConfig(), progress=False, say=lambda _: None)
    capsys.readouterr()
    assert main(["demo", "--seed", "3", "--out", str(demo_dir), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("adr1 demo: error: ") and "rerun with --minimal, or use a new --out" in err


def test_config_checks_its_refinements():
    with pytest.raises(ValueError, match="not pre-trained"):
        DemoConfig(planners=("dit-ddim",), refinements=(("diffusion-drive", "iwm"),))
    with pytest.raises(ValueError, match="unknown variant"):
        DemoConfig(refinements=(("dit-ddim", "critic-of-my-own"),))
