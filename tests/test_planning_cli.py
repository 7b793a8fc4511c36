"""``adr1 evaluate`` and ``adr1 pretrain-policy`` on the procedural fixture."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from adr1.cli import main
from adr1.data.store import DatasetStore
from adr1.planning.evaluate import evaluate
from adr1.planning.evaluation_result import PDMEvaluation
from adr1.planning.interface import SequentialPlanner

KEYS = ("planner", "pdms", "nc", "dac", "ttc", "comfort", "ep", "collision_rate", "per_scenario", "config", "split", "scenarios")


def test_evaluate_writes_pdm_json_with_every_key(tiny_dataset: DatasetStore, tmp_path, capsys):
    assert (
        main(
            [
                "evaluate",
                "--planner",
                "constant-velocity",
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(tmp_path),
                "--split",
                "val",
                "--quiet",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "PDMS" in printed and f"wrote {tmp_path / 'pdm.json'}" in printed
    val_ids = {e["id"] for e in tiny_dataset.entries("val")}
    assert f"evaluated {len(val_ids)} scenarios in " in printed
    result = json.loads((tmp_path / "pdm.json").read_text())
    for key in KEYS:
        assert key in result, key
    assert "seconds" not in result
    assert result["split"] == "val" and set(result["per_scenario"]) == val_ids and result["scenarios"] == len(val_ids)
    rows = list(result["per_scenario"].values())
    for key in ("pdms", "nc", "dac", "ttc", "comfort", "ep"):
        assert result[key] == pytest.approx(np.mean([r[key] for r in rows]))
        assert 0.0 <= result[key] <= 1.0
    assert result["collision_rate"] == pytest.approx(100.0 * np.mean([r["nc"] < 1.0 for r in rows]))
    typed = PDMEvaluation.from_json(tmp_path / "pdm.json")
    assert typed.to_json(tmp_path / "again.json").read_bytes() == (tmp_path / "pdm.json").read_bytes()
    assert result["config"]["scorer"]["progress_distance_threshold"] == 5.0
    assert all(r["reference_progress_m"] >= 0.0 for r in rows)


def test_evaluate_falls_back_to_val_when_there_is_no_test_split(tiny_dataset: DatasetStore, tmp_path):
    store = DatasetStore.create(tmp_path / "no_test", tiny_dataset.grid, "val-only")
    for entry in tiny_dataset.entries("val")[:2]:
        store.add(tiny_dataset.load(entry["id"]), "val")
    said: list[str] = []
    result = evaluate("constant-velocity", store, tmp_path / "ev", progress=False, announce=said.append)
    assert result["requested_split"] == "test" and result["split"] == "val" and result["scenarios"] == 2
    assert any("has no test scenarios; evaluating on the val split instead" in line for line in said)


def test_pdm_json_of_the_same_evaluation_is_byte_identical(tiny_dataset: DatasetStore, tmp_path):
    said: list[str] = []
    for out in ("a", "b"):
        evaluate("rule-based", tiny_dataset, tmp_path / out, split="val-uncurated", batch_size=3, progress=False, announce=said.append)
    assert (tmp_path / "a" / "pdm.json").read_bytes() == (tmp_path / "b" / "pdm.json").read_bytes()
    # the timing is reported, not stored
    n = len(tiny_dataset.entries("val"))
    assert [line.split(" in ")[0] for line in said] == [f"evaluated {n} scenarios"] * 2


def test_pretrain_policy_then_evaluate_the_checkpoint(tiny_dataset: DatasetStore, tmp_path, capsys):
    ckpt = tmp_path / "mlp"
    assert (
        main(
            [
                "pretrain-policy",
                "--planner",
                "ego-mlp",
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(ckpt),
                "--steps",
                "3",
                "--seed",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    assert f"wrote checkpoint {ckpt}" in capsys.readouterr().out
    assert (
        main(
            [
                "evaluate",
                "--planner",
                str(ckpt),
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(tmp_path / "ev"),
                "--split",
                "val",
                "--quiet",
                "--batch-size",
                "5",
            ]
        )
        == 0
    )
    result = json.loads((tmp_path / "ev" / "pdm.json").read_text())
    assert result["planner"] == str(ckpt) and result["split"] == "val"
    assert result["planner_class"].endswith("EgoMLPPlanner")
    assert len(result["per_scenario"]) == len(tiny_dataset.entries("val"))


def test_evaluate_errors(tiny_dataset: DatasetStore, tmp_path, capsys):
    assert main(["evaluate", "--planner", "teleport", "--data", str(tiny_dataset.root), "--out", str(tmp_path)]) == 2
    assert "unknown planner 'teleport'" in capsys.readouterr().err

    class Forgetful(SequentialPlanner):
        name = "forgetful"

        def plan(self, inp):
            return np.zeros((8, 3))

        def plan_batch(self, inputs):
            return np.zeros((len(inputs) - 1, 8, 3))

    with pytest.raises(ValueError, match="plan_batch returned 7 trajectories for 8 inputs"):
        evaluate(Forgetful(), tiny_dataset, tmp_path, split="val", progress=False)
    assert not (tmp_path / "pdm.json").exists()


def _expert_trajectories(store: DatasetStore, split: str) -> dict[str, np.ndarray]:
    return {e["id"]: np.asarray(store.load(e["id"]).expert_trajectory, dtype=np.float64) for e in store.entries(split)}


def test_evaluate_scores_trajectories_from_a_json_or_npz_file(tiny_dataset: DatasetStore, tmp_path, capsys):
    expert = _expert_trajectories(tiny_dataset, "val")
    # the file may hold the dataset's other splits too; only the evaluated split is scored
    extra = _expert_trajectories(tiny_dataset, "train")
    extra_id = next(iter(extra))
    (tmp_path / "plans.json").write_text(json.dumps({k: v.tolist() for k, v in {**expert, extra_id: extra[extra_id]}.items()}))
    ids = np.array(list(expert))
    np.savez(tmp_path / "plans.npz", ids=ids, trajectories=np.stack([expert[i] for i in ids]))
    common = ["--data", str(tiny_dataset.root), "--split", "val", "--quiet"]
    assert main(["evaluate", "--planner", "expert", "--out", str(tmp_path / "expert"), *common]) == 0
    for name in ("plans.json", "plans.npz"):
        assert main(["evaluate", "--trajectories", str(tmp_path / name), "--out", str(tmp_path / name[-4:]), *common]) == 0
    capsys.readouterr()
    reference = json.loads((tmp_path / "expert" / "pdm.json").read_text())
    for out in ("json", ".npz"):
        result = json.loads((tmp_path / out / "pdm.json").read_text())
        assert result["planner"].endswith("plans." + out.lstrip("."))
        assert set(result["per_scenario"]) == set(expert)
        for sid, row in result["per_scenario"].items():
            assert row["pdms"] == reference["per_scenario"][sid]["pdms"]
            assert row["reference_progress_m"] == reference["per_scenario"][sid]["reference_progress_m"]


def test_evaluate_refuses_bad_trajectory_files_naming_the_file_and_id(tiny_dataset: DatasetStore, tmp_path, capsys):
    expert = {k: v.tolist() for k, v in _expert_trajectories(tiny_dataset, "val").items()}
    first = next(iter(expert))
    nan = json.loads(json.dumps(expert))
    nan[first][2][1] = None
    cases = {
        "missing.json": ({k: v for k, v in expert.items() if k != first}, f"no trajectory for scenario '{first}'"),
        "unknown.json": ({**expert, "no-such-clip": expert[first]}, "id 'no-such-clip' is not a scenario of the dataset"),
        "short.json": ({**expert, first: expert[first][:7]}, rf"id '{first}': must be float\[8, 3\].*got shape \(7, 3\)"),
        "nan.json": (nan, f"id '{first}'"),
        "list.json": ([expert[first]], "must be a non-empty JSON object"),
    }
    for name, (content, message) in cases.items():
        (tmp_path / name).write_text(json.dumps(content))
        code = main(
            [
                "evaluate",
                "--trajectories",
                str(tmp_path / name),
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(tmp_path / "out"),
                "--split",
                "val",
                "--quiet",
            ]
        )
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, (name, err)
        assert str(tmp_path / name) in err and re.search(message, err), (name, err)
    np.savez(tmp_path / "bad.npz", ids=np.array([first]), trajectories=np.zeros((2, 8, 3)))
    assert (
        main(
            [
                "evaluate",
                "--trajectories",
                str(tmp_path / "bad.npz"),
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(tmp_path / "out"),
                "--split",
                "val",
                "--quiet",
            ]
        )
        == 2
    )
    assert r"field 'trajectories' must be float[1, 8, 3]" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
