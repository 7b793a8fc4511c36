"""Resume-or-refuse: fingerprints compared field by field."""

from __future__ import annotations

import pytest

from adr1.errors import Adr1Error
from adr1.train.run import RunMismatchError, differing_fields, require_same_run


def test_differing_fields_walk_into_nested_objects():
    stored = {"seed": 0, "model": {"width": 8, "depth": 2}, "data": "a"}
    wanted = {"seed": 0, "model": {"width": 16, "depth": 2}, "data": "b"}
    assert differing_fields(stored, wanted) == ["data is 'a' there, 'b' now", "model.width is 8 there, 16 now"]
    assert differing_fields({"a": 1}, {"a": 1, "b": {"c": 2}}) == ["b is missing there"]
    assert differing_fields(stored, stored) == []


def test_a_run_of_other_settings_is_refused_naming_each_field(tmp_path):
    where = tmp_path / "config.json"
    stored = {"step": 7, "training": {"lr": 0.001, "seed": 0}, "kind": "x"}
    require_same_run(stored, {"kind": "x", "training": {"lr": 0.001, "seed": 0}}, where)  # step is not compared
    with pytest.raises(RunMismatchError) as caught:
        require_same_run(stored, {"kind": "x", "training": {"lr": 0.01, "seed": 1}}, where, "a checkpoint")
    assert str(caught.value) == (
        f"{where}: holds a checkpoint of other settings: field training.lr is 0.001 there, 0.01 now; "
        "field training.seed is 0 there, 1 now; use another --out or the same settings"
    )
    assert isinstance(caught.value, Adr1Error) and isinstance(caught.value, ValueError)
