"""The harness's learning-rate schedules and settings, by hand."""

from __future__ import annotations

import pytest

from adr1.errors import Adr1Error
from adr1.train.schedule import learning_rate
from adr1.train.settings import SettingsError, TrainSettings


def rates(settings: TrainSettings, steps: int) -> list[float]:
    return [learning_rate(settings, step) for step in range(steps)]


def test_constant_is_the_peak_rate_at_every_step():
    assert rates(TrainSettings(steps=3, batch_size=1, lr=0.25), 3) == [0.25, 0.25, 0.25]


def test_linear_warmup_rises_by_a_quarter_then_stays():
    settings = TrainSettings(steps=6, batch_size=1, lr=1.0, schedule="warmup", warmup_steps=4)
    assert rates(settings, 6) == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    assert rates(TrainSettings(steps=2, batch_size=1, lr=0.5, schedule="warmup"), 2) == [0.5, 0.5]


def test_warmup_then_cosine_falls_to_a_tenth():
    settings = TrainSettings(steps=6, batch_size=1, lr=1.0, schedule="warmup-cosine", warmup_steps=2)
    # warm-up 0.5, 1; then 0.1 + 0.45 (1 + cos(pi p)) with p = 0, 1/4, 2/4, 3/4, 1 of the 4 remaining steps
    assert learning_rate(settings, 0) == 0.5 and learning_rate(settings, 1) == 1.0
    assert learning_rate(settings, 2) == pytest.approx(1.0)
    assert learning_rate(settings, 4) == pytest.approx(0.55)
    assert learning_rate(settings, 6) == pytest.approx(0.1)
    assert learning_rate(settings, 50) == pytest.approx(0.1)


def test_bad_settings_name_the_field():
    with pytest.raises(SettingsError, match="schedule must be one of") as caught:
        TrainSettings(steps=1, batch_size=1, lr=1.0, schedule="linear")
    assert isinstance(caught.value, Adr1Error) and isinstance(caught.value, ValueError)
    with pytest.raises(SettingsError, match=r"batch_size must be >= 1, got 0; lr must be positive, got -1"):
        TrainSettings(steps=1, batch_size=0, lr=-1)
    with pytest.raises(SettingsError, match="grad_clip must be positive or None"):
        TrainSettings(steps=1, batch_size=1, lr=1.0, grad_clip=0.0)
    with pytest.raises(SettingsError, match="optimizer must be one of"):
        TrainSettings(steps=1, batch_size=1, lr=1.0, optimizer="sgd")


def test_the_optimiser_of_the_settings():
    import torch

    p = torch.nn.Parameter(torch.zeros(2))
    adam = TrainSettings(steps=1, batch_size=1, lr=0.1, optimizer="adam").make_optimizer([p])
    adamw = TrainSettings(steps=1, batch_size=1, lr=0.1, weight_decay=0.01, betas=(0.9, 0.95)).make_optimizer([p])
    assert type(adam) is torch.optim.Adam and adam.param_groups[0]["weight_decay"] == 0.0
    assert type(adamw) is torch.optim.AdamW and adamw.param_groups[0]["betas"] == (0.9, 0.95)
    assert TrainSettings(steps=1, batch_size=1, lr=0.1).to_dict()["betas"] == [0.9, 0.999]
