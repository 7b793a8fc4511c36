"""Training settings apart from the architectures: the generated flags of the training commands, the resume key, old configs."""

from __future__ import annotations

import argparse
from dataclasses import replace

import pytest

from adr1.cli import build_parser
from adr1.config import ConfigError, config_from_args, flag_name
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig
from adr1.planning.ego_mlp import EgoMLPConfig
from adr1.planning.registry import pretraining
from adr1.train.settings import TrainSettings
from adr1.world_model.presets import TOKENIZER_TRAINING, WORLD_MODEL_TRAINING, MixingSettings

TRAINING_FLAGS = {flag_name(name) for name in TrainSettings.__dataclass_fields__}
COMMANDS = {
    "train-tokenizer": ("--data", "d", "--out", "o"),
    "train-world-model": ("--data", "d", "--tokenizer", "t", "--out", "o"),
    "pretrain-policy": ("--planner", "dit-ddim", "--data", "d", "--out", "o"),
}


def subparser(command: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return sub.choices[command]  # type: ignore[index]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_training_command_has_one_flag_per_training_setting(command):
    flags = {option for action in subparser(command)._actions for option in action.option_strings}
    assert flags >= TRAINING_FLAGS
    assert {"--steps", "--batch-size", "--lr", "--seed", "--checkpoint-every"} <= TRAINING_FLAGS


def test_the_help_shows_each_trainers_own_defaults(monkeypatch):
    monkeypatch.setenv("COLUMNS", "1000")  # one line per flag: no line breaks inside the defaults
    tokenizer = subparser("train-tokenizer").format_help()
    world_model = subparser("train-world-model").format_help()
    policy = subparser("pretrain-policy").format_help()
    assert "(default: 1000)" in tokenizer
    assert "(default: warmup-cosine)" in world_model and "(default: 0.9 0.95)" in world_model and "(default: 50)" in world_model
    assert "(default: ego-mlp, diffusion-drive, dit-ddim: 0.001; diffusion-drive/paper: 0.0003; dit-ddim/paper: 0.0002)" in policy
    assert "(default: ego-mlp: adam; diffusion-drive, diffusion-drive/paper, dit-ddim, dit-ddim/paper: adamw)" in policy


def test_flags_change_only_the_given_fields_of_the_trainers_defaults():
    args = build_parser().parse_args(["train-world-model", *COMMANDS["train-world-model"], "--lr", "0.01", "--betas", "0.8", "0.9"])
    assert config_from_args(TrainSettings, args, base=WORLD_MODEL_TRAINING) == replace(WORLD_MODEL_TRAINING, lr=0.01, betas=(0.8, 0.9))
    assert config_from_args(MixingSettings, args) == MixingSettings(real_ratio=0.8)
    args = build_parser().parse_args(["train-world-model", *COMMANDS["train-world-model"], "--no-counterfactual"])
    assert config_from_args(MixingSettings, args).real_ratio == 1.0
    args = build_parser().parse_args(["train-tokenizer", *COMMANDS["train-tokenizer"], "--steps", "7", "--seed", "2"])
    assert config_from_args(TrainSettings, args, base=TOKENIZER_TRAINING) == replace(TOKENIZER_TRAINING, steps=7, seed=2)
    args = build_parser().parse_args(["pretrain-policy", *COMMANDS["pretrain-policy"], "--batch-size", "0"])
    with pytest.raises(ConfigError, match=r"--batch-size must be >= 1, got 0"):
        config_from_args(TrainSettings, args, base=pretraining("dit-ddim"))


def test_the_resume_key_leaves_out_what_a_continued_run_may_change():
    constant = TrainSettings(steps=5, batch_size=2, lr=0.1, checkpoint_every=3)
    assert "steps" not in constant.resume_key() and "checkpoint_every" not in constant.resume_key()
    assert constant.resume_key()["lr"] == 0.1 and constant.resume_key()["betas"] == [0.9, 0.999]
    cosine = replace(constant, schedule="warmup-cosine")  # its rates depend on the total steps
    assert cosine.resume_key()["steps"] == 5 and "checkpoint_every" not in cosine.resume_key()


def test_old_model_configs_with_training_keys_still_load_and_new_ones_refuse_other_keys():
    old_mlp = {**EgoMLPConfig(hidden=8).to_dict(), "lr": 0.003, "batch_size": 8, "save_every": 5}
    assert EgoMLPConfig.from_dict(old_mlp) == EgoMLPConfig(hidden=8)
    old_dd = {**DiffusionDriveConfig().to_dict(), "lr": 3e-4, "weight_decay": 1e-4, "warmup_steps": 50, "grad_clip": 1.0, "save_every": 9}
    assert DiffusionDriveConfig.from_dict(old_dd) == DiffusionDriveConfig()
    assert "lr" not in EgoMLPConfig().to_dict() and "batch_size" not in DiffusionDriveConfig().to_dict()
    with pytest.raises(ConfigError, match=r"unknown key 'schedule'; EgoMLPConfig has"):
        EgoMLPConfig.from_dict({"schedule": "warmup"})
    with pytest.raises(TypeError, match="lr"):
        EgoMLPConfig(lr=1e-3)  # type: ignore[call-arg]
