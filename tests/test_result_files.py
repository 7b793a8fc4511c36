"""The typed result files: pdm.json and rfb.json read and written key for key, bad fields named with their file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from adr1.benchmark.result import RFBResult
from adr1.io.fields import ResultFileError, json_bytes
from adr1.planning.evaluation_result import PDMEvaluation
from helpers.results import pdm_result, pdm_row, rfb_clip, rfb_result


def _pdm() -> dict:
    return pdm_result("expert", {"s1": pdm_row(0.9, "log1"), "s2": pdm_row(0.5, "log2", collision=True)})


def _rfb() -> dict:
    return rfb_result("iwm", [rfb_clip("f1", "log-a", "static", 3), rfb_clip("s1", "log-b", "none", 0)], f_iou=30.0)


def test_pdm_json_reads_and_writes_the_same_bytes(tmp_path: Path) -> None:
    path = tmp_path / "pdm.json"
    path.write_bytes(json_bytes(_pdm()))
    result = PDMEvaluation.from_json(path)
    assert result.pdms == pytest.approx(0.7) and result.summary.collision_rate == pytest.approx(50.0)
    assert result.summary.intervals["pdms"].units == 2 and result.summary.logs == 2
    assert result.to_json(tmp_path / "again.json").read_bytes() == path.read_bytes()
    summary = PDMEvaluation.from_json(path, rows=False)
    assert summary.per_scenario is None and "per_scenario" not in summary.to_dict(rows=False)
    with pytest.raises(ValueError, match="without its per-scenario rows"):
        summary.to_dict()


def test_rfb_json_reads_and_writes_the_same_bytes(tmp_path: Path) -> None:
    path = tmp_path / "rfb.json"
    path.write_bytes(json_bytes(_rfb()))
    result = RFBResult.from_json(path)
    assert (result.f_iou, result.g_iou, result.clips, result.failure_clips, result.safe_clips) == (30.0, None, 2, 1, 1)
    assert result.intervals["failure"]["f_iou"]["value"] == pytest.approx(30.0)
    assert result.to_json(tmp_path / "again.json").read_bytes() == path.read_bytes()
    assert list(RFBResult.from_json(path, clips=False).to_dict(clips=False)) == [k for k in _rfb() if k != "per_clip"]


@pytest.mark.parametrize(
    ("kind", "make", "edit", "message"),
    [
        (PDMEvaluation, _pdm, lambda d: d.pop("planner"), "field 'planner' is missing"),
        (PDMEvaluation, _pdm, lambda d: d.update(scenarios="2"), "field 'scenarios' must be int"),
        (PDMEvaluation, _pdm, lambda d: d["per_scenario"]["s2"].pop("log"), r"per_scenario\['s2'\]: field 'log' is missing"),
        (PDMEvaluation, _pdm, lambda d: d["intervals"].pop("collision"), "intervals: field 'collision' is missing"),
        (PDMEvaluation, _pdm, lambda d: d["intervals"]["pdms"].pop("units"), "intervals.pdms: not an interval"),
        (RFBResult, _rfb, lambda d: d["dataset"].pop("name"), "dataset: field 'name' is missing"),
        (RFBResult, _rfb, lambda d: d.update(clips=True), "field 'clips' must be int"),
        (RFBResult, _rfb, lambda d: d["per_failure_type"].pop("dynamic"), "per_failure_type: field 'dynamic' is missing"),
        (RFBResult, _rfb, lambda d: d["intervals"]["safe"].pop("logs"), "intervals.safe: field 'logs' is missing"),
    ],
)
def test_a_missing_or_malformed_field_names_the_file_and_field(tmp_path: Path, kind, make, edit, message) -> None:
    doc = make()
    edit(doc)
    path = tmp_path / "result.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultFileError, match=f"{path}: .*{message}"):
        kind.from_json(path)
