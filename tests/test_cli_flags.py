"""The ``adr1`` command line: one flag name per thing across commands, demo settings, one-line errors (parsing only)."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

import adr1.demo.pipeline
from adr1.benchmark.config import RFBConfig
from adr1.cli import build_parser, main
from adr1.config import ConfigError, config_from_args
from adr1.counterfactual.config import SynthesisConfig
from adr1.data.store import StoreError
from adr1.data.validation import ClipValidationError
from adr1.demo.cli import demo_config
from adr1.demo.config import DemoConfig
from adr1.demo.pipeline import DemoError
from adr1.errors import Adr1Error
from adr1.occ3d.layout import Occ3DFormatError
from adr1.occ3d.nuscenes_instances import NuScenesExtraMissing
from adr1.occ3d.reader import ImportConfig
from adr1.occupancy.grid import GridMismatchError
from adr1.planning.curation import CurationError
from adr1.rl.config import RefineConfig
from adr1.world.simulate import ExpertFailure, WorldConfig


def parse(*argv: str):
    return build_parser().parse_args(list(argv))


def test_renamed_flags_are_taken_and_the_old_ones_refused(capsys):
    args = parse("rfb", "--world-model", "oracle", "--data", "d", "--out", "o", "--risk-threshold", "2", "--horizons-s", "1", "2")
    assert args.world_model == "oracle"
    assert config_from_args(RFBConfig, args) == RFBConfig(risk_threshold=2.0, horizons_s=(1.0, 2.0))
    assert parse("evaluate", "--planner", "expert", "--data", "d", "--out", "o").data == "d"
    args = parse(
        "refine",
        "--policy",
        "p",
        "--world-model",
        "w",
        "--data",
        "d",
        "--out",
        "o",
        "--batch-size",
        "3",
        "--without",
        "safety",
        "--without",
        "comfort",
        "--no-4d",
    )
    assert config_from_args(RefineConfig, args) == RefineConfig(batch_size=3, without=("comfort", "safety"), no_4d=True)
    for argv in (
        ["rfb", "--model", "oracle", "--data", "d", "--out", "o"],
        ["evaluate", "--planner", "expert", "--scenarios", "d", "--out", "o"],
        ["refine", "--policy", "p", "--world-model", "w", "--data", "d", "--out", "o", "--batch", "3"],
        ["refine", "--policy", "p", "--world-model", "w", "--data", "d", "--out", "o", "--batch-s", "3"],
    ):
        with pytest.raises(SystemExit) as exit_info:
            parse(*argv)
        assert exit_info.value.code == 2
    capsys.readouterr()


def test_the_ego_source_reaches_refine_and_rfb(capsys):
    refine = ("refine", "--policy", "p", "--world-model", "w", "--data", "d", "--out", "o")
    assert config_from_args(RefineConfig, parse(*refine)).ego_source == "imagined"
    assert config_from_args(RefineConfig, parse(*refine, "--ego-source", "commanded")) == RefineConfig(ego_source="commanded")
    args = parse("rfb", "--world-model", "oracle", "--data", "d", "--out", "o", "--ego-source", "commanded")
    assert config_from_args(RFBConfig, args) == RFBConfig(ego_source="commanded")
    with pytest.raises(SystemExit):
        parse(*refine, "--ego-source", "predicted")
    capsys.readouterr()
    with pytest.raises(ConfigError, match="ego_source"):
        RefineConfig(ego_source="predicted")


def test_config_backed_flags_of_generate_synthesize_and_import():
    args = parse("generate", "--logs", "1", "--out", "o", "--duration", "8", "--families", "cut_in")
    assert config_from_args(WorldConfig, args) == WorldConfig(duration=8.0, families=("cut_in",))
    args = parse("synthesize", "--data", "d", "--out", "o", "--max-candidates", "5", "--allow-offroad-before-collision", "false")
    assert config_from_args(SynthesisConfig, args) == SynthesisConfig(max_candidates=5, allow_offroad_before_collision=False)
    args = parse("import-occ3d", "--root", "r", "--out", "o", "--preset", "tiny", "--scenes", "a", "b", "--test-fraction", "0.5")
    assert config_from_args(ImportConfig, args) == ImportConfig(preset="tiny", scenes=("a", "b"), test_fraction=0.5)


def test_help_shows_defaults_and_field_docstrings():
    text = " ".join(build_parser()._subparsers._group_actions[0].choices["refine"].format_help().split())
    assert "--batch-size N B: observations (train scenarios) per step" in text and "(default: 2)" in text
    assert "--bc {reference-chains,expert-denoising}" in text


def test_demo_preset_config_file_and_flags(tmp_path):
    assert demo_config(parse("demo")) == DemoConfig()
    assert demo_config(parse("demo", "--preset", "minimal")) == DemoConfig.minimal()
    assert demo_config(parse("demo", "--minimal")) == DemoConfig.minimal()
    path = tmp_path / "demo.json"
    path.write_text(json.dumps({"refine_steps": 3, "planners": ["dit-ddim"], "refinements": [["dit-ddim", "iwm"]]}))
    want = replace(DemoConfig.minimal(), refine_steps=3, planners=("dit-ddim",), refinements=(("dit-ddim", "iwm"),))
    assert demo_config(parse("demo", "--minimal", "--config", str(path))) == want
    assert demo_config(parse("demo", "--minimal", "--config", str(path), "--refine-steps", "4")) == replace(want, refine_steps=4)
    path.write_text(json.dumps(DemoConfig.minimal().to_dict()))
    assert demo_config(parse("demo", "--config", str(path))) == DemoConfig.minimal()
    path.write_text(json.dumps({"refine_step": 3}))
    with pytest.raises(ConfigError, match=f"{path}: unknown key 'refine_step'"):
        demo_config(parse("demo", "--config", str(path)))


def test_errors_become_one_line(tmp_path, monkeypatch, capsys):
    path = tmp_path / "demo.json"
    path.write_text(json.dumps({"logs": "many"}))
    assert main(["demo", "--out", str(tmp_path / "run"), "--config", str(path)]) == 2
    assert capsys.readouterr().err == f"adr1 demo: error: {path}: field 'logs': expected an integer, got 'many'\n"

    def fail(*args, **kwargs):
        raise DemoError("the stage failed\nsee the log")

    monkeypatch.setattr(adr1.demo.pipeline, "run_demo", fail)
    assert main(["demo", "--minimal", "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err == "adr1 demo: error: the stage failed see the log\n"


@pytest.mark.parametrize(
    "error",
    [
        DemoError,
        StoreError,
        ClipValidationError,
        Occ3DFormatError,
        GridMismatchError,
        CurationError,
        NuScenesExtraMissing,
        ExpertFailure,
        ConfigError,
    ],
)
def test_our_errors_derive_from_adr1_error(error):
    assert issubclass(error, Adr1Error)
    assert error.__mro__[2] in (ValueError, RuntimeError, ImportError)
