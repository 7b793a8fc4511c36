"""The diffusion planners' mathematics: DDIM steps, chain log-probabilities, sampling, anchors, inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from adr1.occupancy.grid import TINY, GridMismatchError, GridSpec
from adr1.planning.diffusion.anchors import fit_anchors, nearest_anchor
from adr1.planning.diffusion.base import DiffusionPlanner, Exploration
from adr1.planning.diffusion.chains import Chains
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig, DiffusionDrivePlanner
from adr1.planning.diffusion.dit import DiTConfig, DiTPlanner
from adr1.planning.diffusion.encoder import class_histogram, sample_points, token_centers
from adr1.planning.diffusion.normalization import TrajectoryNormalizer
from adr1.planning.diffusion.scheduler import DDIMScheduler, alphas_cumprod
from adr1.planning.interface import PlannerInput
from adr1.planning.observation import EGO_STATUS_SIZE, Observation, ego_status, observations

GRID = GridSpec(shape=(16, 16, 4), voxel=(5.0, 5.0, 1.6), range_min=(-40.0, -40.0, -1.0), name="test16")
SMALL = {"grid": GRID, "patch_size": 2, "encoder_widths": (8, 16), "d_model": 16, "heads": 2, "layers": 1}


def straight(speeds: list[float]) -> torch.Tensor:
    """float[N, 8, 3]: straight constant-speed trajectories (x = v·t, y = 0, yaw = 0)."""
    t = 0.5 * torch.arange(1, 9, dtype=torch.float32)
    traj = torch.zeros(len(speeds), 8, 3)
    traj[:, :, 0] = torch.tensor(speeds)[:, None] * t
    return traj


def random_obs(b: int, seed: int = 0, grid: GridSpec = GRID) -> Observation:
    g = torch.Generator().manual_seed(seed)
    return Observation(
        torch.randint(0, 18, (b, *grid.shape), generator=g),
        torch.randn(b, EGO_STATUS_SIZE, generator=g),
        torch.randint(0, 3, (b,), generator=g),
        grid,
    )


def make(kind: str, seed: int = 0) -> DiffusionPlanner:
    torch.manual_seed(seed)
    expert = straight([1.0, 4.0, 7.0, 10.0]) + torch.tensor([0.0, 1.0, 0.1]) * torch.linspace(-1, 1, 4)[:, None, None]
    if kind == "diffusion-drive":
        planner = DiffusionDrivePlanner(DiffusionDriveConfig(**SMALL, num_anchors=3))
        planner.anchors.copy_(torch.from_numpy(fit_anchors(expert.numpy(), 3, seed=0)))
    else:
        planner = DiTPlanner(DiTConfig(**SMALL, inference_steps=4))
    planner.normalizer.fit(expert, margin=0.1)
    # Random non-zero weights everywhere (the DiT's adaLN-zero start would make its output constant).
    with torch.no_grad():
        for p in planner.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return planner.eval()


PLANNERS = ["diffusion-drive", "dit-ddim"]


# -- scheduler --------------------------------------------------------------------------------


def test_linear_schedule_and_timesteps_by_hand():
    a = alphas_cumprod(1000, "linear")
    assert a[0].item() == pytest.approx(1 - 1e-4) and a[1].item() == pytest.approx((1 - 1e-4) * (1 - (1e-4 + 0.0199 / 999)))
    cosine = alphas_cumprod(100, "cosine")
    assert bool((cosine[1:] < cosine[:-1]).all()) and cosine[-1].item() < 1e-3
    s = DDIMScheduler(100, "cosine", "epsilon", eta=1.0, min_std=0.05, clip_sample=None)
    t, t_prev = s.timesteps(10, 99)
    assert t.tolist() == [99, 89, 79, 69, 59, 49, 39, 29, 19, 9] and t_prev.tolist() == [89, 79, 69, 59, 49, 39, 29, 19, 9, -1]
    assert s.alpha_bar(torch.tensor([-1])).item() == 1.0
    t, t_prev = DDIMScheduler(1000, "linear", "sample", 1.0, 0.05, None).timesteps(2, 50)
    assert t.tolist() == [50, 24] and t_prev.tolist() == [24, -1]
    with pytest.raises(ValueError, match="cannot take"):
        s.timesteps(11, 9)


def test_ddim_step_by_hand():
    s = DDIMScheduler(100, "cosine", "epsilon", eta=0.5, min_std=0.05, clip_sample=None)
    x, eps = torch.tensor([[0.3, -0.2]]), torch.tensor([[0.1, 0.4]])
    t, tp = torch.tensor([50]), torch.tensor([40])
    a, ap = s.alphas_cumprod[50].item(), s.alphas_cumprod[40].item()
    x0 = (x - math.sqrt(1 - a) * eps) / math.sqrt(a)
    sigma = 0.5 * math.sqrt((1 - ap) / (1 - a) * (1 - a / ap))
    mean, std = s.transition(eps, x, t, tp)
    torch.testing.assert_close(mean, math.sqrt(ap) * x0 + math.sqrt(1 - ap - sigma**2) * eps.double().float())
    assert std.item() == pytest.approx(max(sigma, 0.05))
    # Deterministic: η = 0, no noise; a perfect ε̂ lands exactly on the noised x0 of the next step.
    clean = torch.tensor([[0.5, -0.5]])
    noisy = s.add_noise(clean, eps, t)
    torch.testing.assert_close(s.step(eps, noisy, t, tp), s.add_noise(clean, eps, tp))
    torch.testing.assert_close(s.step(eps, noisy, t, torch.tensor([-1])), clean)


def test_sigma_floor_is_respected_on_every_step():
    for eta in (0.0, 1.0):
        s = DDIMScheduler(100, "cosine", "epsilon", eta=eta, min_std=0.07, clip_sample=1.0)
        t, tp = s.timesteps(10, 99)
        _, std = s.transition(torch.zeros(10, 8, 3), torch.zeros(10, 8, 3), t, tp)
        assert bool((std >= 0.07 - 1e-7).all())
        assert std[-1].item() == pytest.approx(0.07)  # the last step has σ_η = 0: the floor alone
        if eta == 1.0:
            assert std[0].item() > 0.5
        _, det = s.transition(torch.zeros(10, 8, 3), torch.zeros(10, 8, 3), t, tp, stochastic=False)
        assert bool((det == 0).all())


# -- the chain log-probability ----------------------------------------------------------------


def hand_log_prob(planner: DiffusionPlanner, obs: Observation, chains: Chains, eta: float | None = None, tau: float = 1.0) -> torch.Tensor:
    """Step by step, with the DDIM formula written out and torch.distributions doing the densities (η: the config's by default)."""
    eta = planner.config.eta if eta is None else eta
    ctx = planner.encode(obs)
    s = planner.scheduler
    total = torch.zeros(chains.batch, chains.group)
    for k, (t, tp) in enumerate(zip(planner.step_t.tolist(), planner.step_t_prev.tolist())):
        x = chains.states[:, :, k]
        out = planner.denoise(ctx, x, torch.full(x.shape[:2], t))
        a = s.alphas_cumprod[t].item()
        ap = 1.0 if tp < 0 else s.alphas_cumprod[tp].item()
        if planner.prediction == "epsilon":
            eps, x0 = out, (x - math.sqrt(1 - a) * out) / math.sqrt(a)
        else:
            eps, x0 = (x - math.sqrt(a) * out) / math.sqrt(1 - a), out
        x0 = x0.clamp(-planner.config.clip_sample, planner.config.clip_sample)
        sigma = eta * math.sqrt((1 - ap) / (1 - a) * (1 - a / ap))
        mean = math.sqrt(ap) * x0 + math.sqrt(max(1 - ap - sigma**2, 0.0)) * eps
        step = torch.distributions.Normal(mean, max(sigma, planner.config.min_std))
        total = total + step.log_prob(chains.states[:, :, k + 1]).sum((-2, -1))
    if chains.choices is not None:
        total = total + torch.distributions.Categorical(logits=planner.anchor_logits(ctx)[:, None] / tau).log_prob(chains.choices)
    return total


@pytest.mark.parametrize("kind", PLANNERS)
def test_log_prob_of_a_sampled_chain_matches_a_direct_gaussian_computation(kind):
    planner = make(kind)
    obs = random_obs(3)
    chains = planner.sample(obs, 5, torch.Generator().manual_seed(1))
    with torch.no_grad():
        expected = hand_log_prob(planner, obs, chains)
    got = planner.log_prob(obs, chains)
    assert got.shape == (3, 5)
    torch.testing.assert_close(got.detach(), expected, rtol=1e-4, atol=1e-3)
    assert (chains.choices is not None) == (kind == "diffusion-drive")


@pytest.mark.parametrize("kind", PLANNERS)
def test_log_prob_is_differentiable_and_imitation_loss_has_gradients(kind):
    planner = make(kind).train()
    obs = random_obs(2)
    chains = planner.sample(obs, 3, torch.Generator().manual_seed(2))
    planner.log_prob(obs, chains).sum().backward()
    encoder_grad = planner.context_encoder.bev.convs[0].weight.grad
    assert encoder_grad is not None and float(encoder_grad.abs().sum()) > 0
    planner.zero_grad()
    loss = planner.imitation_loss(obs, straight([3.0, 5.0]), torch.Generator().manual_seed(3))
    assert loss.ndim == 0 and torch.isfinite(loss)
    loss.backward()
    grads = [p.grad for p in planner.parameters()]
    assert all(g is None or torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads if g is not None) > 0


# -- sampling ---------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", PLANNERS)
def test_sampling_shapes_determinism_and_reproducibility(kind):
    planner = make(kind)
    obs = random_obs(2)
    s = planner.num_steps
    det = planner.sample(obs, 4, stochastic=False)
    assert det.states.shape == (2, 4, s + 1, 8, 3) and det.trajectories.shape == (2, 4, 8, 3)
    torch.testing.assert_close(det.trajectories, planner.sample(obs, 4, stochastic=False).trajectories, rtol=0, atol=0)
    assert bool((det.trajectories == det.trajectories[:, :1]).all())  # all G identical
    torch.testing.assert_close(det.trajectories, planner.normalizer.decode(det.states[:, :, -1]))
    a = planner.sample(obs, 16, torch.Generator().manual_seed(7))
    b = planner.sample(obs, 16, torch.Generator().manual_seed(7))
    torch.testing.assert_close(a.states, b.states, rtol=0, atol=0)
    flat = a.trajectories.reshape(2, 16, -1)
    pairwise = (flat[:, :, None] - flat[:, None]).abs().amax(-1) + torch.eye(16) * 1e9
    assert float(pairwise.min()) > 1e-4  # every pair of chains differs
    assert not a.states.requires_grad and not a.trajectories.requires_grad
    with pytest.raises(ValueError, match=r"needs a torch\.Generator"):
        planner.sample(obs, 2)


def test_diffusion_drive_starts_from_noised_anchors():
    planner = make("diffusion-drive")
    obs = random_obs(2)
    det = planner.sample(obs, 1, stochastic=False)
    ctx = planner.encode(obs)
    best = planner.anchor_logits(ctx).argmax(1)
    assert det.choices[:, 0].tolist() == best.tolist()
    a_bar = planner.scheduler.alphas_cumprod[planner.config.truncation_step].item()
    torch.testing.assert_close(det.states[:, 0, 0], math.sqrt(a_bar) * planner.anchor_states()[best])
    chains = planner.sample(obs, 64, torch.Generator().manual_seed(0))
    assert chains.choices.min() >= 0 and chains.choices.max() < 3
    noise_std = (chains.states[:, :, 0] - math.sqrt(a_bar) * planner.anchor_states()[chains.choices]).std().item()
    assert noise_std == pytest.approx(math.sqrt(1 - a_bar), rel=0.1)


def test_dit_starts_from_pure_noise_and_plans_from_zero():
    planner = make("dit-ddim")
    det = planner.sample(random_obs(2), 1, stochastic=False)
    assert bool((det.states[:, :, 0] == 0).all())
    chains = planner.sample(random_obs(2), 64, torch.Generator().manual_seed(0))
    assert chains.choices is None
    assert chains.states[:, :, 0].std().item() == pytest.approx(1.0, rel=0.1)


@pytest.mark.parametrize("kind", PLANNERS)
def test_observation_rows_are_planned_independently(kind):
    planner = make(kind)
    obs = random_obs(4)
    whole = planner.sample(obs, 1, stochastic=False).trajectories
    part = planner.sample(obs.index(torch.tensor([2, 0])), 1, stochastic=False).trajectories
    torch.testing.assert_close(part, whole[[2, 0]], rtol=1e-5, atol=1e-5)
    repeated = obs.repeat_interleave(2)
    assert len(repeated) == 8 and repeated.command.tolist() == obs.command.repeat_interleave(2).tolist()


# -- exploration ------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", PLANNERS)
def test_default_exploration_is_the_planners_own_policy_bit_for_bit(kind):
    planner = make(kind)
    obs = random_obs(2)
    plain = planner.sample(obs, 4, torch.Generator().manual_seed(3))
    for exploration in (Exploration(), Exploration(eta=planner.config.eta)):
        explored = planner.sample(obs, 4, torch.Generator().manual_seed(3), exploration=exploration)
        assert torch.equal(plain.states, explored.states) and torch.equal(plain.trajectories, explored.trajectories)
        assert plain.choices is None or torch.equal(plain.choices, explored.choices)
        assert torch.equal(planner.log_prob(obs, plain).detach(), planner.log_prob(obs, plain, exploration).detach())


@pytest.mark.parametrize("kind", PLANNERS)
def test_log_prob_is_the_density_the_explored_chains_were_drawn_from(kind):
    planner = make(kind)
    obs = random_obs(2)
    for eta, tau in ((0.0, 1.0), (0.5, 3.0), (2.0, 0.5)):
        exploration = Exploration(anchor_temperature=tau, start_noise_scale=0.5, eta=eta)
        chains = planner.sample(obs, 4, torch.Generator().manual_seed(5), exploration=exploration)
        with torch.no_grad():
            expected = hand_log_prob(planner, obs, chains, eta=eta, tau=tau)
            got = planner.log_prob(obs, chains, exploration)
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-3)
        assert bool(torch.isfinite(got).all())
    # η = 0 draws every step with σ at the floor: the chain of a zero network output moves by min_std-sized steps only.
    s = planner.scheduler
    t, tp = planner.step_t, planner.step_t_prev
    _, std = s.transition(torch.zeros(len(t), 8, 3), torch.zeros(len(t), 8, 3), t, tp, eta=0.0)
    assert torch.allclose(std, torch.full_like(std, planner.config.min_std))


def test_the_anchor_temperature_tempers_the_choice_and_its_log_prob():
    planner = make("diffusion-drive")
    obs = random_obs(2)
    with torch.no_grad():
        ctx = planner.encode(obs)
        logits = planner.anchor_logits(ctx)
        chains = planner.sample(obs, 16, torch.Generator().manual_seed(0), exploration=Exploration(anchor_temperature=4.0))
        torch.testing.assert_close(
            planner.choice_log_prob(ctx, chains.choices, 4.0), torch.log_softmax(logits / 4.0, -1).gather(1, chains.choices)
        )
        p = torch.softmax(logits / 4.0, -1)
        torch.testing.assert_close(planner.choice_entropy(obs, 4.0), -(p * p.log()).sum(-1))
        assert planner.choice_entropy(obs, 1e6).tolist() == pytest.approx([math.log(3)] * 2, abs=1e-5)  # K = 3: uniform
        # A cold choice is the argmax, which the deterministic plan takes at any τ.
        cold = planner.sample(obs, 16, torch.Generator().manual_seed(0), exploration=Exploration(anchor_temperature=1e-4))
        assert bool((cold.choices == logits.argmax(1, keepdim=True)).all())
        det = planner.sample(obs, 1, stochastic=False, exploration=Exploration(anchor_temperature=9.0))
        assert det.choices[:, 0].tolist() == logits.argmax(1).tolist()
    with pytest.raises(NotImplementedError, match="makes no categorical choice"):
        make("dit-ddim").choice_entropy(obs)


@pytest.mark.parametrize("kind", PLANNERS)
def test_start_noise_scale_scales_the_start_noise(kind):
    planner = make(kind)
    obs = random_obs(2)

    def noise_free(chains: Chains) -> torch.Tensor:
        """The start without noise: sqrt(ā) times the chosen anchor (diffusion-drive), the zero state (dit-ddim)."""
        if chains.choices is None:
            return torch.zeros_like(chains.states[:, :, 0])
        a = planner.anchor_states()[chains.choices]
        return planner.scheduler.add_noise(a, torch.zeros_like(a), torch.full(chains.choices.shape, planner.start_step))

    still = planner.sample(obs, 8, torch.Generator().manual_seed(1), exploration=Exploration(start_noise_scale=0.0))
    assert torch.equal(still.states[:, :, 0], noise_free(still))
    full = planner.sample(obs, 8, torch.Generator().manual_seed(1))
    half = planner.sample(obs, 8, torch.Generator().manual_seed(1), exploration=Exploration(start_noise_scale=0.5))
    torch.testing.assert_close(half.states[:, :, 0] - noise_free(half), 0.5 * (full.states[:, :, 0] - noise_free(full)))
    with pytest.raises(ValueError, match="start_noise_scale"):
        Exploration(start_noise_scale=-1.0)
    with pytest.raises(ValueError, match="anchor_temperature"):
        Exploration(anchor_temperature=0.0)


# -- anchors, normalisation, encoder ----------------------------------------------------------


def test_kmeans_anchors_shape_and_determinism():
    speeds = [2.0, 2.1, 1.9, 6.0, 6.1, 5.9, 10.0, 10.1, 9.9]
    traj = straight(speeds).numpy()
    anchors = fit_anchors(traj, 3, seed=0)
    assert anchors.shape == (3, 8, 3) and anchors.dtype == np.float32
    np.testing.assert_array_equal(anchors, fit_anchors(traj, 3, seed=0))
    assert sorted(np.round(anchors[:, -1, 0], 3).tolist()) == [8.0, 24.0, 40.0]  # mean speed x 4 s
    assert np.abs(anchors[..., 1:]).max() == 0.0
    nearest = nearest_anchor(straight([2.2, 9.0]), torch.from_numpy(anchors))
    assert anchors[nearest.numpy(), -1, 0].round(3).tolist() == [8.0, 40.0]
    with pytest.raises(ValueError, match="at least 4 distinct"):
        fit_anchors(traj[:3] * 0 + traj[:1], 4, seed=0)


def test_normalizer_modes_and_ranges_by_hand():
    expert = straight([0.0, 10.0])
    n = TrajectoryNormalizer()
    n.fit(expert, margin=0.1)
    t = 0.5 * torch.arange(1, 9)
    # mean 5 t; x deviates by ±5 t, along one mode t / |t| with coefficients ±5 |t|, so the half range is 5 |t| · 1.2
    torch.testing.assert_close(n.mean[:, 0], 5 * t)
    torch.testing.assert_close(n.modes[0][:, 0], t / t.norm())
    assert n.half_range[0, 0].item() == pytest.approx(5 * t.norm().item() * 1.2, rel=1e-5)
    assert n.half_range[1:, 0].tolist() == pytest.approx([0.1] * 7) and n.half_range[:, 2].tolist() == pytest.approx([0.01] * 8)
    z = n.encode(expert)
    assert z[:, 0, 0].tolist() == pytest.approx([-1 / 1.2, 1 / 1.2], rel=1e-5) and float(z[:, 1:].abs().max()) < 1e-5
    torch.testing.assert_close(n.decode(z), expert, atol=1e-5, rtol=1e-5)
    for d in range(3):
        torch.testing.assert_close(n.modes[d].T @ n.modes[d], torch.eye(8), atol=1e-5, rtol=0)
    # unit noise in the state is smooth in metres: the first x mode moves every pose in proportion to its time
    bump = torch.zeros(8, 3)
    bump[0, 0] = 0.1
    torch.testing.assert_close(
        n.decode(n.encode(expert[1]) + bump) - expert[1],
        torch.stack([0.1 * n.half_range[0, 0] * t / t.norm(), torch.zeros(8), torch.zeros(8)], -1),
        atol=1e-5,
        rtol=1e-5,
    )


def test_class_histogram_and_point_sampling_by_hand():
    occ = torch.full((1, 4, 4, 2), 17)
    occ[0, 0, 0, 0] = 4  # one car voxel in patch (0, 0) at height 0
    occ[0, 3, 3, :] = 11
    hist = class_histogram(occ, 2)
    assert hist.shape == (1, 18 * 2, 2, 2)
    assert hist[0, 4 * 2 + 0, 0, 0].item() == 0.25 and hist[0, 17 * 2 + 0, 0, 0].item() == 0.75
    assert hist[0, 11 * 2 + 1, 1, 1].item() == 0.25 and float(hist.view(18, 2, 2, 2).sum(0).min()) == 1.0
    config = DiffusionConfig(**SMALL)
    first, last = token_centers(config, 0)
    assert (first, last) == (-35.0, 25.0)  # patches of 10 m; tokens on patches 0, 2, 4, 6
    # A feature map equal to its own x (channel 0) and y (channel 1) centre coordinates is read back exactly.
    centers = torch.tensor([-35.0, -15.0, 5.0, 25.0])
    features = torch.stack([centers[:, None].expand(4, 4), centers[None, :].expand(4, 4)])[None]
    xy = torch.tensor([[[[0.0, -20.0], [12.5, 3.0]]]])
    torch.testing.assert_close(sample_points(features, xy, config)[0, 0], xy[0, 0])


# -- bad input --------------------------------------------------------------------------------


def test_bad_inputs_are_clear_errors(tiny_dataset):
    planner = make("dit-ddim")
    with pytest.raises(GridMismatchError, match="dit-ddim: observation"):
        planner.sample(random_obs(1, grid=TINY), 1, stochastic=False)
    expert = straight([1.0, 2.0])
    expert[1, 3, 2] = float("nan")
    with pytest.raises(ValueError, match="expert trajectory 1 pose 3 field yaw is NaN"):
        planner.imitation_loss(random_obs(2), expert)
    with pytest.raises(ValueError, match=r"expert must be float\[2, 8, 3\]"):
        planner.imitation_loss(random_obs(2), straight([1.0]))
    inp = PlannerInput.from_scenario(tiny_dataset.load(tiny_dataset.entries("val")[0]["id"]))
    obs = observations([inp])
    assert obs.occupancy.dtype == torch.int64 and obs.ego_status.shape == (1, EGO_STATUS_SIZE)
    assert obs.ego_status[0, 0].item() == pytest.approx(inp.ego_speed / 10.0)
    np.testing.assert_allclose(ego_status(inp)[2:], (inp.history_poses / [10.0, 10.0, 0.5]).ravel(), rtol=1e-6)
    broken = inp.__class__(**{**inp.__dict__, "occupancy": np.full(inp.occupancy.shape, 30, np.uint8)})
    with pytest.raises(ValueError, match="field 'occupancy': class ids \\[30\\] are out of range"):
        observations([broken])
    short = inp.__class__(**{**inp.__dict__, "history_poses": inp.history_poses[:2]})
    with pytest.raises(ValueError, match="field 'history_poses' must be float\\[4, 3\\]"):
        observations([short])
    with pytest.raises(ValueError, match="occupancy must be int64"):
        Observation(obs.occupancy.float(), obs.ego_status, obs.command, obs.grid)
    dd = make("diffusion-drive")
    chains = dd.sample(random_obs(1), 2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="must carry their choices"):
        dd.log_prob(random_obs(1), Chains(chains.states, None, chains.trajectories))
    with pytest.raises(ValueError, match="makes no categorical choice"):
        planner.log_prob(random_obs(1), Chains(torch.zeros(1, 2, 5, 8, 3), torch.zeros(1, 2, dtype=torch.int64), torch.zeros(1, 2, 8, 3)))
    with pytest.raises(ValueError, match="chains must have 4 steps"):
        planner.log_prob(random_obs(1), chains)
