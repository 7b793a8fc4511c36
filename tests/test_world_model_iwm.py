"""The Impartial World Model: forecaster, TAG, fidelity loss, imagine, training, checkpoints, DDP."""

from __future__ import annotations

import json
import os
import shutil
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from adr1.attention import Attention, KeyValueCache
from adr1.cli import main
from adr1.data.clip import AgentTable
from adr1.data.store import DatasetStore
from adr1.occupancy.classes import FREE
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.occupancy.grid import GridMismatchError, GridSpec
from adr1.train.run import RunMismatchError
from adr1.train.settings import TrainSettings
from adr1.world_model import History, load_world_model, world_model_by_name
from adr1.world_model.baselines import stamp_rollouts
from adr1.world_model.checkpoint import WorldModelCheckpointError, load_iwm
from adr1.world_model.fidelity import ego_centroid, fidelity_loss
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import (
    TOKENIZER_TRAINING,
    WORLD_MODEL_TRAINING,
    ForecasterConfig,
    MixingSettings,
    TokenizerConfig,
    forecaster_preset,
    tokenizer_preset,
)
from adr1.world_model.priors import motion_compensated_last
from adr1.world_model.tag import TrajectoryAwareGate, trajectory_mask
from adr1.world_model.tokenizer import SceneTokenizer
from adr1.world_model.tokens import clip_frames, tokenize_store
from adr1.world_model.train_tokenizer import QUALITY_FILE, load_tokenizer, save_tokenizer, train_tokenizer
from adr1.world_model.train_world_model import check_tokenizer_frame, fidelity_weight_at, train_world_model
from helpers.ddp import free_port, leave_rank

GRID = GridSpec(shape=(32, 32, 4), voxel=(2.5, 2.5, 1.6), range_min=(-40.0, -40.0, -1.0), name="micro")
"""The same ±40 m extent as the real grids, coarse enough for tests."""


def micro_tokenizer(grid: GridSpec = GRID) -> SceneTokenizer:
    torch.manual_seed(0)
    config = TokenizerConfig(
        name="micro", grid=grid, class_embed_dim=4, widths=(8, 8), latent_dim=16, codebook_size=32, vq_kmeans_init=False
    )
    return SceneTokenizer(config)


def micro_config(**overrides) -> ForecasterConfig:
    """A micro forecaster; the mechanics tests use it without a prior, in the anchor frame (the prior has its own tests)."""
    base = ForecasterConfig(
        name="micro",
        frame="anchor",
        prior="none",
        d_model=32,
        heads=2,
        encoder_layers=1,
        decoder_layers=1,
        mlp_ratio=2,
        tag_channels=4,
        fidelity_frames=2,
    )
    return replace(base, **overrides)


def micro_model(**overrides) -> ImpartialWorldModel:
    tokenizer = micro_tokenizer()
    torch.manual_seed(1)
    return ImpartialWorldModel(tokenizer, micro_config(**overrides))


def straight_poses(batch: int, speed: float = 5.0, future: int = 6) -> torch.Tensor:
    """float[B, F, 3]: driving straight along +x at ``speed`` m/s, 0.5 s apart."""
    t = 0.5 * torch.arange(1, future + 1, dtype=torch.float32)
    poses = torch.zeros(batch, future, 3)
    poses[..., 0] = speed * t
    return poses


def random_tokens(batch: int, model: ImpartialWorldModel, seed: int = 0) -> torch.Tensor:
    h, w = model.tokenizer.config.latent_shape
    return torch.randint(0, model.tokenizer.config.codebook_size, (batch, 10, h, w), generator=torch.Generator().manual_seed(seed))


# --- forecaster ------------------------------------------------------------------------------------


def test_forecaster_shapes_and_every_parameter_gets_a_gradient():
    model = micro_model()
    tokens, poses = random_tokens(2, model), straight_poses(2)
    generators = [torch.Generator().manual_seed(i) for i in range(2)]
    parts = model.training_losses(tokens, poses, scheduled_sampling=0.5, generators=generators)
    parts["total"].backward()
    h, w = model.tokenizer.config.latent_shape
    logits = model.forecaster(model.latents(tokens[:, :4]), model.latents(tokens[:, 3:9]), poses)
    assert logits.shape == (2, 6, h, w, 32)
    missing = [n for n, p in model.forecaster.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == []
    assert all(p.grad is None for p in model.tokenizer.parameters())
    assert set(parts) == {"total", "tokens", "fidelity", "accuracy"}
    assert parts["fidelity"] > 0


def test_decoder_is_causal_in_time():
    model = micro_model().eval()
    tokens, poses = random_tokens(1, model), straight_poses(1)
    history, inputs = model.latents(tokens[:, :4]), model.latents(tokens[:, 3:9])
    changed = inputs.clone()
    changed[:, 4:] = torch.randn_like(changed[:, 4:])
    with torch.no_grad():
        a, b = model.forecaster(history, inputs, poses), model.forecaster(history, changed, poses)
    assert torch.allclose(a[:, :4], b[:, :4], atol=1e-5)
    assert not torch.allclose(a[:, 4:], b[:, 4:])


def test_the_forecast_depends_on_the_commanded_trajectory():
    model = micro_model().eval()
    tokens = random_tokens(1, model)
    history, inputs = model.latents(tokens[:, :4]), model.latents(tokens[:, 3:9])
    left = straight_poses(1)
    left[..., 1] = 6.0
    with torch.no_grad():
        assert not torch.allclose(model.forecaster(history, inputs, straight_poses(1)), model.forecaster(history, inputs, left))


def test_forecaster_rejects_wrong_shapes():
    model = micro_model()
    tokens = random_tokens(1, model)
    with pytest.raises(ValueError, match="history"):
        model.forecaster.encode(model.latents(tokens[:, :3]), straight_poses(1))
    with pytest.raises(ValueError, match="poses"):
        model.forecaster.encode(model.latents(tokens[:, :4]), straight_poses(1, future=5))
    with pytest.raises(ValueError, match="tokens must be"):
        model.training_losses(tokens[:, :9], straight_poses(1), 0.0, [torch.Generator()])


def test_paper_preset_has_the_paper_sizes():
    paper = forecaster_preset("paper")
    assert (paper.encoder_layers + paper.decoder_layers, paper.heads, paper.d_model) == (24, 16, 1024)
    assert forecaster_preset("tiny").token_shape(tokenizer_preset("tiny").latent_shape) == (13, 13)
    with pytest.raises(ValueError, match="divisible"):
        ForecasterConfig(name="bad", d_model=30, heads=4)


# --- TAG -------------------------------------------------------------------------------------------


def test_trajectory_mask_marks_the_cells_the_footprint_covers():
    # TINY latent cells of 3.2 m; a pose at the origin heading +x covers x in [-1.13, 4.05], |y| <= 1.15.
    grid = GridSpec(shape=(100, 100, 8), voxel=(0.8, 0.8, 0.8), range_min=(-40.0, -40.0, -1.0))
    mask = trajectory_mask(torch.zeros(1, 1, 3), grid, (25, 25))[0, 0]
    # Cell centres are -38.4 + 3.2 i (cell 12 at 0 m); the grown footprint (+1.6 m) spans x in [-2.73, 5.65] and
    # |y| <= 2.75, which holds the centres 0 and 3.2 m along x (cells 12, 13) and 0 m along y (cell 12).
    assert {(int(i), int(j)) for i, j in torch.nonzero(mask)} == {(12, 12), (13, 12)}
    turned = trajectory_mask(torch.tensor([[[0.0, 0.0, np.pi / 2]]]), grid, (25, 25))[0, 0]
    assert {(int(i), int(j)) for i, j in torch.nonzero(turned)} == {(12, 12), (12, 13)}


def test_gate_lies_in_zero_one_and_has_the_token_resolution():
    gate = TrajectoryAwareGate(channels=4, stride=2)
    with torch.no_grad():
        for p in gate.parameters():
            p.normal_(0, 3.0)
    with torch.no_grad():
        out = gate(trajectory_mask(straight_poses(3), GRID, (8, 8)))
    assert out.shape == (3, 1, 4, 4)
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    assert not torch.allclose(out, out.flatten()[0])
    assert TrajectoryAwareGate(4, 2)(torch.zeros(1, 1, 25, 25)).shape == (1, 1, 13, 13)


def test_no_tag_means_no_gate_parameters():
    assert micro_model(tag=False).forecaster.gate is None
    assert micro_model().forecaster.gate is not None


# --- fidelity --------------------------------------------------------------------------------------


def _ego_logits_at(grid: GridSpec, ix: int, iy: int) -> torch.Tensor:
    """Confident ego logits on the 2x2 columns (ix..ix+1, iy..iy+1), z level 1."""
    logits = torch.full((1, *grid.shape), -30.0)
    logits[0, ix : ix + 2, iy : iy + 2, 1] = 30.0
    return logits


def test_fidelity_loss_is_zero_for_an_exact_ego_and_grows_with_displacement():
    logits = _ego_logits_at(GRID, 15, 15)  # column centres ±1.25 m: the block's centroid is (0, 0)
    assert torch.allclose(ego_centroid(logits, GRID), torch.zeros(1, 2), atol=1e-6)
    d = NAVSIM_EGO.rear_axle_to_center
    exact = torch.tensor([[-d, 0.0, 0.0]])  # rear axle behind the box centre at (0, 0)
    assert float(fidelity_loss(logits, exact, GRID)) < 1e-9
    losses = [float(fidelity_loss(logits, exact + torch.tensor([[shift, 0.0, 0.0]]), GRID)) for shift in (1.0, 2.0, 4.0)]
    assert losses == pytest.approx([1.0, 4.0, 16.0], rel=1e-5)
    turned = torch.tensor([[0.0, -d, np.pi / 2]])  # heading +y: the box centre lies d ahead along +y
    assert float(fidelity_loss(logits, turned, GRID)) < 1e-9


def test_fidelity_loss_checks_its_inputs():
    with pytest.raises(ValueError, match="ego logits"):
        ego_centroid(torch.zeros(1, 5, 5, 5), GRID)
    with pytest.raises(ValueError, match="one per decoded frame"):
        fidelity_loss(_ego_logits_at(GRID, 3, 3), torch.zeros(2, 3), GRID)


def test_no_fidelity_gives_a_zero_fidelity_term():
    model = micro_model(fidelity_weight=0.0)
    parts = model.training_losses(random_tokens(1, model), straight_poses(1), 0.0, [torch.Generator()])
    assert float(parts["fidelity"]) == 0.0 and torch.equal(parts["total"], parts["tokens"])


# --- learning --------------------------------------------------------------------------------------


def test_the_fidelity_weight_ramps_up_over_its_share_of_training():
    config = micro_config(fidelity_weight=0.02, fidelity_ramp=0.5)
    assert [fidelity_weight_at(config, step, 100) for step in (0, 25, 50, 99)] == [0.0, pytest.approx(0.01), 0.02, 0.02]
    assert fidelity_weight_at(micro_config(fidelity_weight=0.0), 25, 100) == 0.0
    with pytest.raises(ValueError, match="fidelity_ramp"):
        micro_config(fidelity_ramp=0.0)


def test_a_zero_fidelity_weight_leaves_the_token_loss_alone():
    model = micro_model()
    tokens = torch.randint(0, model.tokenizer.config.codebook_size, (2, 10, *model.tokenizer.config.latent_shape))
    poses = straight_poses(2)
    parts = model.training_losses(tokens, poses, 0.0, [torch.Generator().manual_seed(i) for i in range(2)], fidelity_weight=0.0)
    assert float(parts["fidelity"]) > 0 and torch.equal(parts["total"], parts["tokens"])


def test_a_micro_model_overfits_one_clip():
    model = micro_model(fidelity_weight=0.0, scheduled_sampling_max=0.0)
    tokens, poses = random_tokens(1, model, seed=3), straight_poses(1)
    optimizer = torch.optim.AdamW(model.forecaster.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        parts = model.training_losses(tokens, poses, 0.0, [torch.Generator()])
        optimizer.zero_grad()
        parts["total"].backward()
        optimizer.step()
        first = first if first is not None else float(parts["tokens"].detach())
    assert first > 3.0
    assert float(parts["tokens"]) < 0.3 and float(parts["accuracy"]) > 0.95
    predicted = model.rollout(tokens[:, :4], poses)
    assert float((predicted == tokens[:, 4:]).float().mean()) > 0.9


# --- imagine ---------------------------------------------------------------------------------------


def _history(grid: GridSpec = GRID) -> History:
    """A 4-frame history on ``grid``: road at z0, a car block ahead, the ego at the origin."""
    semantics = np.full((4, *grid.shape), FREE, dtype=np.uint8)
    semantics[..., 0] = 11
    cx, cy = grid.shape[0] // 2, grid.shape[1] // 2
    semantics[:, cx + 2 : cx + 4, cy - 1 : cy + 1, 1] = 4
    ego = np.zeros((4, *grid.shape), dtype=bool)
    ego[:, cx, cy, 1] = True
    poses = np.zeros((4, 3), dtype=np.float32)
    return History(
        clip_id="synthetic",
        grid=grid,
        semantics=semantics,
        ego=ego,
        valid=np.ones_like(ego),
        instances=np.zeros(semantics.shape, np.int32),
        ego_poses=poses,
        ego_speed=np.zeros(4, np.float32),
        ego_accel=np.zeros(4, np.float32),
        agents=AgentTable.empty(),
        command="straight",
        route=np.array([[0.0, 0.0], [40.0, 0.0]], np.float32),
        speed_limit=10.0,
        source="test",
    )


def test_imagine_follows_the_world_model_protocol():
    model = micro_model()
    trajectories = straight_poses(3).numpy().astype(np.float64)
    trajectories[1, :, 1] = 3.0
    a = model.imagine(_history(), trajectories)
    assert a.semantics.shape == (3, 6, *GRID.shape) and a.semantics.dtype == np.uint8
    assert a.ego.shape == a.semantics.shape and a.ego.dtype == np.bool_
    b = model.imagine(_history(), trajectories)
    assert np.array_equal(a.semantics, b.semantics) and np.array_equal(a.ego, b.ego)
    model.rollout_batch = 1
    c = model.imagine(_history(), trajectories)
    assert np.array_equal(a.semantics, c.semantics)


def test_attention_with_a_cache_equals_one_causal_pass():
    torch.manual_seed(0)
    attention = Attention(8, 2)
    x, memory = torch.randn(3, 5, 8), torch.randn(3, 4, 8)
    with torch.no_grad():
        full = attention(x, causal=True)
        cache = KeyValueCache()
        parts = [attention(x[:, :1], causal=True, cache=cache), attention(x[:, 1:3], causal=True, cache=cache)]
        parts += [attention(x[:, i : i + 1], causal=True, cache=cache) for i in (3, 4)]
        cross, cross_cache = attention(x, memory), KeyValueCache()
        cross_steps = [attention(x[:, i : i + 1], memory, cache=cross_cache) for i in range(5)]
    assert cache.length == 5 and cross_cache.length == 4
    assert torch.allclose(torch.cat(parts, dim=1), full, atol=1e-6)
    assert torch.allclose(torch.cat(cross_steps, dim=1), cross, atol=1e-6)


def _two_observations_times_three_rollouts(model: ImpartialWorldModel) -> tuple[torch.Tensor, torch.Tensor]:
    """History indices int64[6, 4, h, w] (B = 2 observations, G = 3 rollouts each) and poses float[6, 6, 3]."""
    history = random_tokens(2, model, seed=3)[:, :4].repeat_interleave(3, dim=0)
    poses = straight_poses(6)
    poses[1::3, :, 1] = 3.0
    poses[2::3, :, 0] *= 2.0
    return history, poses


def test_the_cached_rollout_gives_the_tokens_and_logits_of_the_uncached_one():
    model = micro_model().eval()
    history, poses = _two_observations_times_three_rollouts(model)
    cached, uncached = model.rollout(history, poses, cached=True), model.rollout(history, poses, cached=False)
    assert torch.equal(cached, uncached)
    assert len(torch.unique(cached.flatten(1), dim=0)) > 1  # the six rollouts differ
    with torch.no_grad():  # the logits of each step: one frame on a cache against all frames so far
        memory = model.forecaster.encode(model.latents(history), poses)
        inputs = model.latents(torch.cat([history[:, -1:], cached[:, :-1]], dim=1))
        full = model.forecaster.decode(memory, inputs, poses)
        cache = model.forecaster.new_cache()
        steps = torch.cat([model.forecaster.decode(memory, inputs[:, k : k + 1], poses, cache) for k in range(6)], dim=1)
    assert torch.allclose(steps, full, atol=1e-5)
    assert torch.equal(full.argmax(-1), cached)
    with pytest.raises(ValueError, match="after 6"):
        model.forecaster.decode(memory, inputs[:, :1], poses, cache)


def test_imagine_gives_the_same_futures_with_and_without_the_rollout_cache():
    model = micro_model()
    trajectories = straight_poses(3).numpy().astype(np.float64)
    trajectories[1, :, 1] = 3.0
    trajectories[2, :, 0] *= 2.0
    a = model.imagine(_history(), trajectories)
    model.cached_rollout = False
    b = model.imagine(_history(), trajectories)
    assert np.array_equal(a.semantics, b.semantics) and np.array_equal(a.ego, b.ego)


def test_decode_takes_the_first_maximal_class_and_decodes_repeated_frames_once():
    model = micro_model().eval()
    indices = random_tokens(1, model, seed=5)[0, :4]
    indices = indices[[0, 1, 0, 2, 1, 3, 3]]
    calls = []
    original = model.tokenizer.decode
    model.tokenizer.decode = lambda latents: calls.append(len(latents)) or original(latents)
    semantics, ego = model.decode(indices)
    assert sum(calls) == 4
    class_logits, ego_logits = original(model.latents(indices))
    assert torch.equal(semantics, class_logits.argmax(dim=1).to(torch.uint8)) and torch.equal(ego, ego_logits > 0)
    assert semantics.is_contiguous() and semantics.shape == (7, *GRID.shape)


def test_scheduled_sampling_reuses_the_encoding_and_gives_the_two_pass_loss():
    model = micro_model()
    tokens, poses = random_tokens(2, model), straight_poses(2)
    generators = [torch.Generator().manual_seed(i) for i in range(2)]
    model.training_losses(tokens, poses, 0.5, generators, fidelity_weight=0.0)["total"].backward()
    grads = [p.grad.clone() for p in model.forecaster.parameters()]
    model.forecaster.zero_grad()
    # The same loss as two full passes: the teacher-forced prediction, then the swapped inputs (the same draws).
    history, inputs = model.latents(tokens[:, :4]), model.latents(tokens[:, 3:9])
    swap = torch.stack([torch.rand(5, generator=torch.Generator().manual_seed(i)) < 0.5 for i in range(2)])
    assert swap.any() and not swap.all()
    with torch.no_grad():
        predicted = model.forecaster(history, inputs, poses).argmax(dim=-1)
    inputs = inputs.clone()
    inputs[:, 1:][swap] = model.latents(predicted[:, :-1][swap])
    logits = model.forecaster(history, inputs, poses)
    torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), tokens[:, 4:].reshape(-1)).backward()
    assert all(torch.allclose(a, p.grad, atol=1e-6) for a, p in zip(grads, model.forecaster.parameters()))


def test_imagine_rejects_bad_trajectories_and_other_grids():
    model = micro_model()
    bad = straight_poses(1).numpy().astype(np.float64)
    bad[0, 2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.imagine(_history(), bad)
    with pytest.raises(ValueError, match="F = 5"):
        model.imagine(_history(), straight_poses(1, future=5).numpy())
    other = GridSpec(shape=(16, 16, 4), voxel=(5.0, 5.0, 1.6), range_min=(-40.0, -40.0, -1.0), name="other")
    with pytest.raises(GridMismatchError):
        model.imagine(_history(other), straight_poses(1).numpy())


# --- the motion-compensated prior ----------------------------------------------------------------


def _ego_history() -> History:
    """:func:`_history` ego-centred: every history pose is the origin, so only the convention's name changes."""
    return replace(_history(), frame="ego")


def _turning(g: int = 2) -> np.ndarray:
    """float64[G, 6, 3]: straight at 5 m/s, and (rollout 1) 4 m to the left with a 0.3 rad yaw."""
    trajectories = straight_poses(g).numpy().astype(np.float64)
    trajectories[1, :, 1] = 4.0
    trajectories[1, :, 2] = 0.3
    return trajectories


def test_the_prior_is_warp_last_ego_centred_and_copy_last_in_the_anchor_frame():
    trajectories = _turning()
    ego = motion_compensated_last(_ego_history(), trajectories)
    warp = world_model_by_name("warp-last").imagine(_ego_history(), trajectories)
    assert np.array_equal(ego.semantics, warp.semantics) and np.array_equal(ego.ego, warp.ego)
    anchor = motion_compensated_last(_history(), trajectories)
    assert (anchor.semantics == _history().semantics[-1]).all()
    assert np.array_equal(anchor.ego, stamp_rollouts(GRID, trajectories))


def test_a_forecaster_with_a_prior_trains_every_parameter_and_starts_from_the_prior_codes():
    model = micro_model(frame="ego", prior="voxels", copy_logit=4.0)
    tokens, poses = random_tokens(2, model), straight_poses(2)
    prior = random_tokens(2, model, seed=9)[:, :6]
    parts = model.training_losses(tokens, poses, 0.5, [torch.Generator().manual_seed(i) for i in range(2)], prior_codes=prior)
    parts["total"].backward()
    missing = [n for n, p in model.forecaster.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == [] and model.forecaster.copy_logit.grad is not None
    with pytest.raises(ValueError, match="give the prior's codes"):
        model.training_losses(tokens, poses, 0.0, [torch.Generator()] * 2)
    with torch.no_grad():
        plain = micro_model(frame="ego", prior="voxels", copy_logit=0.0)
        memory = plain.forecaster.encode(plain.latents(tokens[:, :4]), poses)
        inputs = plain.latents(tokens[:, 3:9])
        without = plain.forecaster.decode(memory, inputs, poses, prior=plain.prior(prior))
        plain.forecaster.copy_logit.fill_(4.0)
        bonus = plain.forecaster.decode(memory, inputs, poses, prior=plain.prior(prior)) - without
    assert torch.allclose(bonus, 4.0 * torch.nn.functional.one_hot(prior, 32).float(), atol=1e-5)


def test_a_model_that_keeps_every_prior_code_imagines_the_prior_voxel_for_voxel():
    trajectories = _turning()
    for frame, history in (("ego", _ego_history()), ("anchor", _history())):
        model = micro_model(frame=frame, prior="voxels", copy_logit=1e4)
        imagined = model.imagine(history, trajectories)
        prior = motion_compensated_last(history, trajectories)
        assert np.array_equal(imagined.semantics, prior.semantics) and np.array_equal(imagined.ego, prior.ego), frame
    tokens_only = micro_model(frame="ego", prior="tokens", copy_logit=1e4)
    imagined = tokens_only.imagine(_ego_history(), trajectories)
    prior = motion_compensated_last(_ego_history(), trajectories)
    codes = tokens_only.tokenizer.eval().codes(prior.semantics.reshape(-1, *GRID.shape), prior.ego.reshape(-1, *GRID.shape))
    decoded, _ = tokens_only.decode(codes)
    assert np.array_equal(imagined.semantics.reshape(-1, *GRID.shape), decoded.numpy())


def test_keep_prior_replaces_whole_latent_cells_at_every_height():
    model = micro_model(prior="voxels")
    d = model.tokenizer.config.downsample
    h, w = model.tokenizer.config.latent_shape
    decoded = (np.zeros((1, 1, *GRID.shape), np.uint8), np.zeros((1, 1, *GRID.shape), bool))
    prior = (np.full((1, 1, *GRID.shape), 7, np.uint8), np.ones((1, 1, *GRID.shape), bool))
    kept = np.zeros((1, 1, h, w), bool)
    kept[0, 0, 2, 3] = True
    semantics, ego = model.keep_prior(decoded, prior, kept)
    expected = np.zeros(GRID.shape, bool)
    expected[2 * d : 3 * d, 3 * d : 4 * d, :] = True
    assert np.array_equal(semantics[0, 0] == 7, expected) and np.array_equal(ego[0, 0], expected)


def test_ego_centred_decoder_tokens_see_the_step_s_motion():
    anchor, ego = micro_model(frame="anchor").forecaster, micro_model(frame="ego").forecaster
    poses = torch.tensor(
        [[[2.0, 0.0, 0.0], [4.0, 0.0, 0.0], [5.0, 1.0, 0.5 * np.pi], [5.0, 3.0, 0.5 * np.pi], [5, 5, 0.5 * np.pi], [5, 7, np.pi]]]
    )
    assert torch.equal(anchor.decoder_poses(poses), poses)
    step = ego.decoder_poses(poses)[0]
    assert torch.allclose(step[0], torch.tensor([-2.0, 0.0, 0.0]))
    assert torch.allclose(step[1], torch.tensor([-2.0, 0.0, 0.0]))
    assert torch.allclose(step[2], torch.tensor([-1.0, 1.0, -0.5 * np.pi]), atol=1e-6)
    assert torch.allclose(step[3], torch.tensor([-2.0, 0.0, 0.0]), atol=1e-6)


def test_the_cached_rollout_with_a_prior_gives_the_uncached_tokens():
    model = micro_model(frame="ego", prior="voxels", copy_logit=0.5).eval()
    history, poses = _two_observations_times_three_rollouts(model)
    prior = random_tokens(6, model, seed=4)[:, :6]
    assert torch.equal(model.rollout(history, poses, True, prior), model.rollout(history, poses, False, prior))


def test_token_tables_hold_every_frame_and_each_future_prior_in_the_model_s_frame(tiny_dataset, tokenizer_dir, tmp_path):
    tokenizer = load_tokenizer(tokenizer_dir).eval()
    ego = tokenize_store(tokenizer, tiny_dataset, "train", tmp_path, "ego", progress=False)
    anchor = tokenize_store(tokenizer, tiny_dataset, "train", tmp_path, "anchor", progress=False)
    assert len(list(tmp_path.glob("tokens-*.npz"))) == 2
    clip = tiny_dataset.load_clip(str(ego.ids[0]))
    assert ego.tokens.shape[1] == clip.num_frames and ego.prior.shape[1] == clip.num_frames - clip.history
    semantics, body, prior_semantics, prior_ego = clip_frames(clip, "ego")
    assert np.array_equal(ego.tokens[0], tokenizer.codes(semantics, body).numpy())
    assert np.array_equal(ego.prior[0], tokenizer.codes(prior_semantics, prior_ego).numpy())
    assert np.array_equal(anchor.tokens[0], tokenizer.codes(clip.semantics, clip.ego).numpy())
    warp = world_model_by_name("warp-last").imagine(History.from_clip(clip, "ego"), clip.ego_poses[clip.history :][None].astype(float))
    assert np.array_equal(prior_semantics, warp.semantics[0])
    again = tokenize_store(tokenizer, tiny_dataset, "train", tmp_path, "ego", progress=False)
    assert np.array_equal(again.prior, ego.prior)


# --- training, checkpoints, CLI -----------------------------------------------------------------


@pytest.fixture(scope="module")
def tokenizer_dir(tiny_dataset: DatasetStore, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("tokenizer")
    config = tokenizer_preset("tiny", widths=(8, 8), class_embed_dim=2, latent_dim=16, codebook_size=32, vq_kmeans_init=False)
    train_tokenizer(tiny_dataset, out, config, replace(TOKENIZER_TRAINING, steps=1, batch_size=2), progress=False)
    return out


REAL_ONLY = MixingSettings(no_counterfactual=True)


def _settings(**overrides) -> TrainSettings:
    return replace(WORLD_MODEL_TRAINING, **{"steps": 3, "batch_size": 2, "warmup_steps": 1, "seed": 5, **overrides})


def test_resume_gives_the_same_next_loss(tiny_dataset, tokenizer_dir, tmp_path):
    config = micro_config(frame="ego", prior="voxels")
    whole = train_world_model(
        tiny_dataset, tokenizer_dir, tmp_path / "whole", preset=config, settings=_settings(), mixing=REAL_ONLY, progress=False
    )
    first = train_world_model(
        tiny_dataset, tokenizer_dir, tmp_path / "split", preset=config, settings=_settings(), mixing=REAL_ONLY, until=2, progress=False
    )
    assert first["step"] == 2
    rest = train_world_model(
        tiny_dataset, tokenizer_dir, tmp_path / "split", preset=config, settings=_settings(), mixing=REAL_ONLY, progress=False
    )
    assert rest["last"] == whole["last"]
    a, b = load_iwm(tmp_path / "whole"), load_iwm(tmp_path / "split")
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    lines = (tmp_path / "split" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [1, 2, 3]
    assert (tmp_path / "split" / "loss_curve.png").stat().st_size > 0


def test_a_checkpoint_of_other_settings_is_refused(tiny_dataset, tokenizer_dir, tmp_path):
    train_world_model(
        tiny_dataset, tokenizer_dir, tmp_path / "run", preset=micro_config(), settings=_settings(steps=1), mixing=REAL_ONLY, progress=False
    )
    with pytest.raises(RunMismatchError, match=r"field forecaster.tag is True there, False now"):
        train_world_model(
            tiny_dataset,
            tokenizer_dir,
            tmp_path / "run",
            preset=micro_config(tag=False),
            settings=_settings(steps=1),
            mixing=REAL_ONLY,
            progress=False,
        )
    with pytest.raises(RunMismatchError, match=r"field training.lr is 0.001 there, 0.1 now"):
        train_world_model(
            tiny_dataset,
            tokenizer_dir,
            tmp_path / "run",
            preset=micro_config(),
            settings=_settings(steps=1, lr=0.1),
            mixing=REAL_ONLY,
            progress=False,
        )


def test_resume_with_a_retrained_tokenizer_is_refused(tiny_dataset, tokenizer_dir, tmp_path):
    tokenizer = tmp_path / "tokenizer"
    shutil.copytree(tokenizer_dir, tokenizer)
    train_world_model(
        tiny_dataset,
        tokenizer,
        tmp_path / "run",
        preset=micro_config(),
        settings=_settings(steps=2),
        mixing=REAL_ONLY,
        until=1,
        progress=False,
    )
    config = tokenizer_preset("tiny", widths=(8, 8), class_embed_dim=2, latent_dim=16, codebook_size=32, vq_kmeans_init=False)
    train_tokenizer(tiny_dataset, tokenizer, config, replace(TOKENIZER_TRAINING, steps=2, batch_size=2), progress=False)
    with pytest.raises(RunMismatchError, match=r"field data.tokenizer_weights_sha256 is '[0-9a-f]+' there"):
        train_world_model(
            tiny_dataset, tokenizer, tmp_path / "run", preset=micro_config(), settings=_settings(steps=2), mixing=REAL_ONLY, progress=False
        )


@pytest.mark.parametrize(("ego_error", "fidelity", "warns"), [(9.0, True, True), (1.0, True, False), (9.0, False, False)])
def test_fidelity_warns_about_a_tokenizer_that_draws_no_ego(tiny_dataset, tokenizer_dir, tmp_path, ego_error, fidelity, warns):
    tokenizer = tmp_path / "tokenizer"
    shutil.copytree(tokenizer_dir, tokenizer)
    (tokenizer / QUALITY_FILE).write_text(json.dumps({"step": 1, "ego_centroid_m": ego_error}))
    config = micro_config(fidelity_weight=0.02 if fidelity else 0.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train_world_model(
            tiny_dataset, tokenizer, tmp_path / "run", preset=config, settings=_settings(steps=1), mixing=REAL_ONLY, progress=False
        )
    said = [str(w.message) for w in caught if "ego-centroid error" in str(w.message)]
    assert said == (
        [
            f"{tokenizer / QUALITY_FILE}: the tokenizer's ego-centroid error is {ego_error:.1f} m (limit 2.0 m); "
            "the fidelity loss will be noise until the tokenizer draws the ego (train it longer, or --no-fidelity)"
        ]
        if warns
        else []
    )
    assert json.loads((tmp_path / "run" / "config.json").read_text())["tokenizer_quality"]["ego_centroid_m"] == ego_error


def test_a_tokenizer_of_another_grid_is_refused(tiny_dataset, tmp_path):
    model = micro_tokenizer()
    save_tokenizer(tmp_path, model, 0)
    with pytest.raises(GridMismatchError):
        train_world_model(
            tiny_dataset, tmp_path, tmp_path / "run", preset=micro_config(), settings=_settings(steps=1), mixing=REAL_ONLY, progress=False
        )


def test_counterfactual_pool_is_required_below_ratio_one(tiny_dataset, tokenizer_dir, tmp_path):
    with pytest.raises(ValueError, match="counterfactual pool"):
        train_world_model(
            tiny_dataset,
            tokenizer_dir,
            tmp_path / "run",
            preset=micro_config(),
            settings=_settings(),
            mixing=MixingSettings(real_ratio=0.8),
            progress=False,
        )


def test_cli_trains_and_the_checkpoint_loads_as_a_world_model(tiny_dataset, tokenizer_dir, tmp_path, capsys):
    out = tmp_path / "iwm"
    rc = main(
        [
            "train-world-model",
            "--data",
            str(tiny_dataset.root),
            "--tokenizer",
            str(tokenizer_dir),
            "--out",
            str(out),
            "--steps",
            "1",
            "--batch-size",
            "1",
            "--no-counterfactual",
            "--no-tag",
            "--no-fidelity",
            "--quiet",
        ]
    )
    assert rc == 0 and str(out) in capsys.readouterr().out
    config = json.loads((out / "config.json").read_text())
    assert config["world_model"] == "iwm" and config["forecaster"]["tag"] is False
    assert config["forecaster"]["frame"] == "ego" and config["forecaster"]["prior"] == "voxels"
    assert config["forecaster"]["fidelity_weight"] == 0.0 and config["mixing"] == {"real_ratio": 1.0, "no_counterfactual": True}
    assert config["training"]["schedule"] == "warmup-cosine" and config["training"]["steps"] == 1
    model = load_world_model(out)
    assert isinstance(model, ImpartialWorldModel) and model.name == "iwm" and model.frame == "ego"
    clip = tiny_dataset.load_clip(tiny_dataset.entries()[0]["id"])
    imagined = model.imagine(History.from_clip(clip, "ego"), clip.ego_poses[clip.history :][None].astype(np.float64))
    assert imagined.semantics.shape == (1, 6, *clip.grid.shape)
    with pytest.raises(ValueError, match="reads ego-frame histories"):
        model.imagine(History.from_clip(clip), clip.ego_poses[clip.history :][None].astype(np.float64))


def test_a_world_model_in_another_frame_than_its_tokenizer_draws_a_warning(tokenizer_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_tokenizer_frame(tokenizer_dir, "ego", warn=True) == "ego"
    with pytest.warns(UserWarning, match="trained on ego-frame frames and this world model forecasts in the anchor frame"):
        check_tokenizer_frame(tokenizer_dir, "anchor", warn=True)


def test_a_checkpoint_written_before_the_frame_and_prior_fields_loads_as_anchor_without_prior(tiny_dataset, tokenizer_dir, tmp_path):
    out = tmp_path / "old"
    config = micro_config(frame="anchor", prior="none")
    train_world_model(tiny_dataset, tokenizer_dir, out, preset=config, settings=_settings(steps=1), mixing=REAL_ONLY, progress=False)
    meta = json.loads((out / "config.json").read_text())
    for key in ("frame", "prior", "copy_logit"):
        del meta["forecaster"][key]
    (out / "config.json").write_text(json.dumps(meta))
    model = load_iwm(out)
    assert model.frame == "anchor" and model.config.prior == "none" and model.forecaster.prior_in is None


def test_load_iwm_names_a_broken_checkpoint(tmp_path):
    (tmp_path / "config.json").write_text(
        json.dumps({"world_model": "other", "format": 2, "step": 1, "files": {"model": "model-000001.safetensors"}})
    )
    with pytest.raises(WorldModelCheckpointError, match="expected 'iwm'"):
        load_iwm(tmp_path)


# --- DDP -------------------------------------------------------------------------------------------


def _ddp_worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    model = micro_model()
    ddp = torch.nn.parallel.DistributedDataParallel(model.forecaster)
    tokens, poses = random_tokens(4, model, seed=9), straight_poses(4)
    share = slice(2 * rank, 2 * rank + 2)
    generators = [torch.Generator().manual_seed(j) for j in range(share.start, share.stop)]
    model.training_losses(tokens[share], poses[share], 0.5, generators, forecaster=ddp)["total"].backward()
    grads = torch.cat([p.grad.flatten() for p in model.forecaster.parameters()])
    torch.save(grads, os.path.join(out, f"grad-{rank}.pt"))
    dist.destroy_process_group()
    leave_rank()


def test_ddp_with_two_gloo_processes_matches_the_full_batch_gradient(tmp_path):
    mp.spawn(_ddp_worker, args=(2, free_port(), str(tmp_path)), nprocs=2, join=True)
    g0, g1 = (torch.load(tmp_path / f"grad-{r}.pt") for r in (0, 1))
    assert torch.equal(g0, g1)
    model = micro_model()
    tokens, poses = random_tokens(4, model, seed=9), straight_poses(4)
    generators = [torch.Generator().manual_seed(j) for j in range(4)]
    model.training_losses(tokens, poses, 0.5, generators)["total"].backward()
    full = torch.cat([p.grad.flatten() for p in model.forecaster.parameters()])
    assert torch.allclose(g0, full, atol=1e-5, rtol=1e-4)
