"""Paired comparisons of pdm.json files: pairing by scenario, intervals by log, refusals."""

import json

import pytest

from adr1.cli import main
from adr1.compare import compare_files, verdict
from adr1.planning.pdm_summary import compare_pdm, summarise
from helpers.results import pdm_result, pdm_row, rfb_clip, rfb_result


def test_summary_means_and_intervals_by_log():
    rows = [pdm_row(0.5, "a"), pdm_row(0.5, "a"), pdm_row(1.0, "b", collision=True)]
    s = summarise(rows)
    assert s["pdms"] == pytest.approx(2.0 / 3.0)
    assert s["collision_rate"] == pytest.approx(100.0 / 3.0)
    assert s["logs"] == 2
    # Resampled logs {a, a}, {a, b}, {b, b}: means 0.5, 2/3, 1.0, so the 95 % interval is [0.5, 1.0].
    assert (s["intervals"]["pdms"]["low"], s["intervals"]["pdms"]["high"]) == (0.5, 1.0)


def test_summary_refuses_rows_without_a_log():
    row = pdm_row(1.0, "a")
    del row["log"]
    with pytest.raises(ValueError, match="no 'log' field"):
        summarise([row])


def test_paired_difference_uses_common_scenarios_only():
    a = pdm_result("a", {f"s{i}": pdm_row(0.9, f"log{i % 4}") for i in range(12)})
    b = pdm_result("b", {f"s{i}": pdm_row(0.7, f"log{i % 4}") for i in range(4, 16)})
    c = compare_pdm(a, b)
    assert c["scenarios"] == 8 and c["only_in_a"] == 4 and c["only_in_b"] == 4 and c["logs"] == 4
    d = c["difference"]["pdms"]
    assert d["value"] == pytest.approx(0.2) and d["low"] == pytest.approx(0.2) and d["high"] == pytest.approx(0.2)
    assert verdict(d) == "A better"
    assert verdict(c["difference"]["collision"], higher_is_better=False) == "noise"


def test_one_common_log_gives_no_verdict():
    a = pdm_result("a", {"s1": pdm_row(0.9, "log1"), "s2": pdm_row(0.8, "log1")})
    b = pdm_result("b", {"s1": pdm_row(0.7, "log1"), "s2": pdm_row(0.7, "log1")})
    d = compare_pdm(a, b)["difference"]["pdms"]
    assert d["value"] == pytest.approx(0.15) and d["low"] is None and verdict(d) == "too few logs"


def test_comparison_refuses_files_with_no_common_scenarios(tmp_path):
    a = pdm_result("a", {"s1": pdm_row(0.9, "log1")})
    b = pdm_result("b", {"s2": pdm_row(0.7, "log2")})
    (tmp_path / "a.json").write_text(json.dumps(a))
    (tmp_path / "b.json").write_text(json.dumps(b))
    with pytest.raises(ValueError, match="no scenario in common"):
        compare_files(tmp_path / "a.json", tmp_path / "b.json")


def test_comparison_refuses_other_scorer_settings_and_other_logs():
    a = pdm_result("a", {"s1": pdm_row(0.9, "log1")})
    b = pdm_result("b", {"s1": pdm_row(0.7, "log1")})
    b["config"]["scorer"] = {"tracker": "spline"}
    with pytest.raises(ValueError, match="different PDM scorer settings"):
        compare_pdm(a, b)
    c = pdm_result("c", {"s1": pdm_row(0.7, "log9")})
    with pytest.raises(ValueError, match="disagree on the log of scenario 's1'"):
        compare_pdm(a, c)


def test_cli_prints_the_table_and_writes_json(tmp_path, capsys):
    a = pdm_result("better", {f"s{i}": pdm_row(0.9 if i % 2 else 0.8, f"log{i % 5}") for i in range(20)})
    b = pdm_result("worse", {f"s{i}": pdm_row(0.6, f"log{i % 5}") for i in range(20)})
    for name, r in (("a", a), ("b", b)):
        (tmp_path / f"{name}.json").write_text(json.dumps(r))
    out = tmp_path / "cmp.json"
    assert main(["compare", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "20 common scenarios from 5 logs" in printed
    assert "pdms" in printed and "A better" in printed
    assert json.loads(out.read_text())["difference"]["pdms"]["value"] == pytest.approx(0.25)


def test_cli_refuses_mixed_kinds_in_one_line(tmp_path, capsys):
    (tmp_path / "a.json").write_text(json.dumps(pdm_result("a", {"s1": pdm_row(0.9, "l")})))
    (tmp_path / "b.json").write_text(json.dumps({"model": "copy-last", "g_iou": 30.0}))
    assert main(["compare", str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err
    assert "is a pdm result" in err and "rfb result" in err and "Traceback" not in err


def _rfb(model: str, f_iou_hits: list[int]) -> dict:
    """An rfb.json of three clips from three logs (two static failures, one safe original): only f-IoU counts differ."""
    clips = [("f1", "log-a", "static"), ("f2", "log-b", "static"), ("s1", "log-c", "none")]
    return rfb_result(model, [rfb_clip(cid, log, kind, hits) for (cid, log, kind), hits in zip(clips, f_iou_hits)])


def test_cli_compares_two_rfb_files_on_their_common_clips(tmp_path, capsys):
    (tmp_path / "a.json").write_text(json.dumps(_rfb("warp-last", [8, 6, 0])))
    (tmp_path / "b.json").write_text(json.dumps(_rfb("copy-last", [2, 2, 0])))
    out = tmp_path / "cmp.json"
    assert main(["compare", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "3 common clips (ego-centred frames) from 3 logs" in printed
    assert "failure.f_iou" in printed and "A better" in printed and "safe.risk_flagged" in printed
    # f-IoU on the failure clips: A 14/20, B 4/20 → +50 points; every resample of logs a and b gives 40 .. 60.
    d = json.loads(out.read_text())["difference"]["failure.f_iou"]
    assert d["value"] == pytest.approx(50.0) and 40.0 <= d["low"] <= d["high"] <= 60.0
