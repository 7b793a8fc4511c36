"""adr1.config: the JSON form, checked loading, validation at construction, help text and generated flags."""

from __future__ import annotations

import argparse
import enum
import json
from dataclasses import dataclass, field, fields
from typing import Literal

import pytest

from adr1.benchmark.config import RFBConfig
from adr1.config import (
    ArgumentParser,
    Config,
    ConfigError,
    add_config_flags,
    choices,
    config_from_args,
    field_docs,
    from_dict,
    read_config,
    to_dict,
)
from adr1.counterfactual.config import KinematicLimits, SynthesisConfig
from adr1.demo.config import DemoConfig
from adr1.errors import Adr1Error
from adr1.occ3d.reader import ImportConfig
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig
from adr1.planning.diffusion.dit import DiTConfig
from adr1.planning.ego_mlp import EgoMLPConfig
from adr1.planning.pdm import PDMConfig
from adr1.planning.rule_based import RuleBasedConfig
from adr1.planning.tracking import TrackerConfig
from adr1.reward import RewardConfig
from adr1.rl.config import RefineConfig
from adr1.world.simulate import WorldConfig
from adr1.world_model.presets import FORECASTER_PRESETS, TOKENIZER_PRESETS, TokenizerConfig

EVERY_CONFIG = (
    TOKENIZER_PRESETS["tiny"],
    FORECASTER_PRESETS["paper"],
    DiffusionDriveConfig(),
    DiTConfig(),
    EgoMLPConfig(),
    PDMConfig(),
    RuleBasedConfig(),
    TrackerConfig(),
    RFBConfig(),
    RewardConfig(),
    RefineConfig(),
    SynthesisConfig(),
    KinematicLimits(),
    DemoConfig.minimal(),
    WorldConfig(),
    ImportConfig(),
)


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class Toy(Config):
    count: int = 3
    """How many toys."""
    ratio: float = 0.5
    """Share of red toys."""
    name: str = "toy"
    mode: Literal["fast", "slow"] = "fast"
    """Speed of play."""
    colour: Colour = Colour.RED
    sizes: tuple[float, ...] = (1.0, 2.0)
    """Toy sizes in metres."""
    pair: tuple[int, int] = (0, 1)
    tags: tuple[str, ...] = field(default=(), metadata=choices(("a", "b", "c")))
    loud: bool = False
    """Whether it squeaks."""
    limit: float | None = None

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ConfigError(f"Toy.count must be at least 1, got {self.count}")


@pytest.mark.parametrize("config", EVERY_CONFIG, ids=lambda c: type(c).__name__)
def test_every_config_round_trips_through_json(config):
    data = json.loads(json.dumps(config.to_dict(), allow_nan=False))
    assert data == to_dict(config)
    assert type(config).from_dict(data) == config


def test_saved_forms_keep_their_earlier_shape():
    # The forms checkpoints and result files already hold: tuples as lists, sets sorted, nested objects.
    assert to_dict(RefineConfig(without=("safety",)))["without"] == ["safety"]
    reward = RewardConfig().to_dict()
    assert reward["non_drivable"] == [12, 13, 14, 16] and reward["disabled"] == [] and reward["ego"]["wheelbase"] == 3.089
    assert to_dict(TOKENIZER_PRESETS["tiny"])["grid"] == {
        "shape": [100, 100, 8],
        "voxel": [0.8, 0.8, 0.8],
        "range_min": [-40.0, -40.0, -1.0],
        "name": "tiny",
    }
    assert to_dict(Toy())["colour"] == "red" and to_dict(Toy())["pair"] == [0, 1]


def test_unknown_and_missing_keys_are_named_with_where():
    with pytest.raises(ConfigError, match=r"^refine.json: unknown key 'gruop'; RefineConfig has .*group"):
        RefineConfig.from_dict({"gruop": 3}, "refine.json")
    with pytest.raises(ConfigError, match=r"^TokenizerConfig: missing key 'grid'"):
        TokenizerConfig.from_dict({"name": "x"})
    with pytest.raises(ConfigError, match="expected a JSON object"):
        from_dict(Toy, [1, 2], "toy.json")


def test_wrong_types_are_named():
    with pytest.raises(ConfigError, match=r"^t: field 'count': expected an integer, got '3'"):
        Toy.from_dict({"count": "3"}, "t")
    with pytest.raises(ConfigError, match=r"field 'count': expected an integer, got True"):
        Toy.from_dict({"count": True})
    with pytest.raises(ConfigError, match=r"field 'sizes'\[1\]: expected a number, got 'x'"):
        Toy.from_dict({"sizes": [1, "x"]})
    with pytest.raises(ConfigError, match=r"field 'pair': expected 2 items"):
        Toy.from_dict({"pair": [1, 2, 3]})
    with pytest.raises(ConfigError, match=r"field 'mode': must be one of 'fast', 'slow'"):
        Toy.from_dict({"mode": "medium"})
    with pytest.raises(ConfigError, match=r"field 'tags'\[0\]: must be one of 'a', 'b', 'c'"):
        Toy.from_dict({"tags": ["d"]})
    with pytest.raises(ConfigError, match=r"field 'reward': field 'c_base': expected a number"):
        RFBConfig.from_dict({"reward": {"c_base": "one"}})
    assert Toy.from_dict({"ratio": 1, "limit": None, "colour": "blue"}) == Toy(ratio=1.0, colour=Colour.BLUE)


def test_from_dict_over_a_base_and_renamed_keys():
    base = Toy(count=5, name="base")
    assert from_dict(Toy, {"ratio": 0.25}, base=base) == Toy(count=5, name="base", ratio=0.25)
    old = {**DiffusionDriveConfig().to_dict(), "train_steps": 500}
    del old["diffusion_timesteps"]
    assert DiffusionDriveConfig.from_dict(old).diffusion_timesteps == 500
    with pytest.raises(ConfigError, match="both 'train_steps' and its new name 'diffusion_timesteps'"):
        DiffusionDriveConfig.from_dict({**old, "diffusion_timesteps": 500})
    assert RefineConfig.from_dict({"batch": 4}).batch_size == 4


def test_validation_runs_at_construction():
    with pytest.raises(ConfigError, match=r"EgoMLPConfig.hidden must be a finite number > 0, got 0"):
        EgoMLPConfig(hidden=0)
    with pytest.raises(ConfigError, match=r"PDMConfig.ttc_weight must be a finite number >= 0"):
        PDMConfig(ttc_weight=-1.0)
    with pytest.raises(ValueError, match="speed_fractions in \\(0, 1\\]"):
        RuleBasedConfig(speed_fractions=(1.5,))
    with pytest.raises(ConfigError, match="stride must be an integer >= 1"):
        ImportConfig(stride=0)
    with pytest.raises(ConfigError, match=r"^x.json: Toy.count must be at least 1"):
        Toy.from_dict({"count": 0}, "x.json")
    assert issubclass(ConfigError, Adr1Error) and issubclass(ConfigError, ValueError)


def test_read_config_names_the_file(tmp_path):
    path = tmp_path / "toy.json"
    path.write_text('{"count": 2, "colour": "blue"}')
    assert read_config(Toy, path) == Toy(count=2, colour=Colour.BLUE)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match=f"{path}: not valid JSON"):
        read_config(Toy, path)


def test_field_docs_are_the_attribute_docstrings():
    docs = field_docs(Toy)
    assert docs["count"] == "How many toys." and docs["loud"] == "Whether it squeaks."
    assert "name" not in docs and "colour" not in docs
    assert field_docs(RefineConfig)["batch_size"].startswith("B: observations")


@pytest.mark.parametrize("config", EVERY_CONFIG, ids=lambda c: type(c).__name__)
def test_every_field_of_every_config_has_its_help(config):
    docs = field_docs(type(config))
    assert [f.name for f in fields(config) if not docs.get(f.name)] == []


def _toy_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="toy")
    add_config_flags(parser, Toy)
    return parser


def test_generated_flags_have_help_defaults_and_choices():
    text = _toy_parser().format_help()
    for expected in (
        "--count N",
        "How many toys. (default: 3)",
        "--mode {fast,slow}",
        "Speed of play. (default: fast)",
        "--colour {red,blue}",
        "(default: red)",
        "--sizes X [X ...]",
        "Toy sizes in metres. (default: 1.0 2.0)",
        "--pair N N",
        "--tags {a,b,c} [{a,b,c} ...]",
        "--loud [BOOL]",
        "--limit X",
        "(default: None)",
    ):
        assert expected in " ".join(text.split()), expected


def test_flags_build_the_config_over_a_base():
    parser = _toy_parser()
    args = parser.parse_args(
        [
            "--count",
            "4",
            "--mode",
            "slow",
            "--sizes",
            "3",
            "4",
            "--tags",
            "a",
            "--tags",
            "c",
            "--loud",
            "--colour",
            "blue",
            "--pair",
            "5",
            "6",
        ]
    )
    assert config_from_args(Toy, args) == Toy(
        count=4, mode="slow", sizes=(3.0, 4.0), tags=("a", "c"), loud=True, colour=Colour.BLUE, pair=(5, 6)
    )
    base = Toy(count=9, ratio=0.1)
    assert config_from_args(Toy, parser.parse_args(["--ratio", "0.2"]), base) == Toy(count=9, ratio=0.2)
    assert config_from_args(Toy, parser.parse_args(["--loud", "false"]), Toy(loud=True)).loud is False
    with pytest.raises(ConfigError, match=r"^command line: --count must be at least 1, got 0"):
        config_from_args(Toy, parser.parse_args(["--count", "0"]))


def test_excluded_fields_get_no_flag_and_are_not_read():
    parser = ArgumentParser(prog="toy")
    parser.add_argument("--count", type=int, default=7, help="the command's own count")
    add_config_flags(parser, Toy, exclude=("count",))
    args = parser.parse_args(["--count", "2", "--ratio", "0.3"])
    assert config_from_args(Toy, args, exclude=("count",)) == Toy(ratio=0.3) and args.count == 2


@dataclass(frozen=True)
class Needs:
    steps: int
    """Steps in total."""
    lr: float = 0.1
    """Learning rate."""


def test_a_field_without_default_gets_a_required_flag(capsys):
    parser = ArgumentParser(prog="needs")
    add_config_flags(parser, Needs)
    assert config_from_args(Needs, parser.parse_args(["--steps", "5"])) == Needs(steps=5)
    assert "--steps N Steps in total." in " ".join(parser.format_help().split())
    with pytest.raises(SystemExit):
        parser.parse_args(["--lr", "0.2"])
    assert "the following arguments are required: --steps" in capsys.readouterr().err


def test_no_abbreviated_flags():
    parser = _toy_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["--cou", "4"])
    assert argparse.ArgumentParser().allow_abbrev and not parser.allow_abbrev
