"""One-clip synthesis on the procedural fixture: each failure mode shows its failure, checked on the voxels."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from adr1.counterfactual import (
    FAILURE_MODES,
    EgoState,
    FailureFrames,
    KinematicLimits,
    SynthesisConfig,
    candidate_targets,
    decompose,
    drivable_base_z,
    ego_state,
    failure_frames,
    judge,
    synthesize_clip,
)
from adr1.counterfactual.targets import body_obstacle_columns
from adr1.data import AgentTable
from adr1.occupancy import (
    DRIVABLE,
    DYNAMIC,
    FREE,
    NON_DRIVABLE,
    STATIC_OBSTACLE,
    TINY,
    class_mask,
    footprint_surface,
    surface_class,
)

# Fixture clips known to yield each mode (found by trying every fixture clip with seed 5; the world's event
# timing and topology mix changed the fixture's logs, so these were chosen again).
SOURCES = {"dynamic": "s11-log00001-k015", "static": "s11-log00000-k023", "offroad": "s11-log00000-k011"}
THRESHOLD = SynthesisConfig().offroad_threshold


@pytest.fixture(scope="module")
def attempts(tiny_dataset):
    """For each mode: (source clip, attempt) from the fixture clip known to produce it."""
    out = {}
    for mode, cid in SOURCES.items():
        source = tiny_dataset.load_clip(cid)
        out[mode] = (source, synthesize_clip(source, mode, seed=5))
    return out


def _hits(clip, classes) -> np.ndarray:
    """Per frame: does any ego voxel share a voxel with a class in ``classes`` (computed here, on full arrays)?"""
    return (class_mask(classes)[clip.semantics] & clip.ego).reshape(clip.num_frames, -1).any(axis=1)


def _offroad(clip) -> np.ndarray:
    table = class_mask(NON_DRIVABLE)
    return np.array([table[s].mean() >= THRESHOLD for s in footprint_surface(clip.semantics, clip.grid, clip.ego_poses)])


@pytest.mark.parametrize("mode", FAILURE_MODES)
def test_each_mode_produces_its_failure_at_the_recorded_frame(attempts, mode: str) -> None:
    _, attempt = attempts[mode]
    clip = attempt.clip
    assert clip is not None, f"{mode}: {dict(attempt.rejections)}"
    f = clip.failure
    assert f.type == mode and clip.history <= f.frame < clip.num_frames
    dynamic, static, offroad = _hits(clip, DYNAMIC), _hits(clip, STATIC_OBSTACLE), _offroad(clip)
    planned = {"dynamic": dynamic, "static": static, "offroad": offroad}[mode]
    assert planned[f.frame], f"{mode}: no {mode} failure at the recorded frame {f.frame}"
    assert not planned[: f.frame].any(), f"{mode}: the failure already happens before frame {f.frame}"
    if mode == "offroad":
        assert not (dynamic | static)[: f.frame + 1].any(), "an off-road clip collides at or before its off-road onset"
    else:
        other = static if mode == "dynamic" else dynamic
        assert not other[: f.frame + 1].any(), "another kind of collision comes first"
    assert "counterfactual" in clip.tags and f"cf-{mode}" in clip.tags
    assert f.target == attempt.target.point


def test_world_and_history_are_unchanged(attempts) -> None:
    for source, attempt in attempts.values():
        clip, h = attempt.clip, source.history
        for name in ("semantics", "valid", "instances", "route"):
            assert np.array_equal(getattr(clip, name), getattr(source, name)), name
        assert np.array_equal(clip.ego[:h], source.ego[:h])
        assert np.array_equal(clip.ego_poses[:h], source.ego_poses[:h])
        assert np.array_equal(clip.ego_speed[:h], source.ego_speed[:h])
        assert clip.command == source.command and clip.agents.frame.shape == source.agents.frame.shape
        assert not np.array_equal(clip.ego_poses[h:], source.ego_poses[h:])
        assert clip.ego[h:].any(axis=(1, 2, 3)).all(), "the ego channel is stamped at every future frame"


def test_safe_source_clips_show_no_failure(tiny_dataset) -> None:
    for entry in tiny_dataset.entries():
        frames = failure_frames(tiny_dataset.load_clip(entry["id"]), THRESHOLD)
        assert frames.safe, f"{entry['id']}: {frames}"


def test_trajectories_respect_the_kinematic_limits(attempts) -> None:
    lim = KinematicLimits()
    for source, attempt in attempts.values():
        clip, t = attempt.clip, source.history - 1
        p = clip.ego_poses[t:, :2].astype(np.float64)
        steps = np.diff(p, axis=0)
        speed = np.hypot(*steps.T) / 0.5
        assert speed.max() <= lim.max_speed + 1e-3
        accel = np.diff(np.concatenate([[source.ego_speed[t]], speed])) / 0.5
        assert np.abs(accel).max() <= lim.max_long_accel + 1e-3
        # Menger curvature of consecutive triples (independent of the profile's own definition).
        a, b, c = p[:-2], p[1:-1], p[2:]
        cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        sides = np.hypot(*(b - a).T) * np.hypot(*(c - b).T) * np.hypot(*(c - a).T)
        menger = 2 * cross / np.maximum(sides, 1e-9)
        assert menger.max() <= lim.max_curvature * 1.05
        mid = 0.5 * (speed[:-1] + speed[1:])
        assert (mid**2 * menger).max() <= lim.max_lat_accel * 1.1
        assert np.allclose(clip.ego_speed[t + 1 :], speed, atol=1e-4)
        # Headings follow the path: within a few degrees of the chord directions around each pose.
        chord = np.arctan2(steps[:, 1], steps[:, 0])
        yaw = clip.ego_poses[t + 1 :, 2]
        gap = np.abs(np.angle(np.exp(1j * (yaw - chord))))
        assert gap.max() < math.radians(25)


def test_synthesis_is_deterministic(tiny_dataset, attempts) -> None:
    source, first = attempts["static"]
    again = synthesize_clip(source, "static", seed=5)
    assert np.array_equal(first.clip.ego, again.clip.ego) and np.array_equal(first.clip.ego_poses, again.clip.ego_poses)
    assert first.rejections == again.rejections
    other = synthesize_clip(source, "static", seed=6)
    assert other.clip is None or not np.array_equal(other.clip.ego_poses, first.clip.ego_poses)


def test_decomposition_separates_static_world_agents_and_ego(tiny_dataset) -> None:
    clip = tiny_dataset.load_clip(SOURCES["dynamic"])
    dec = decompose(clip)
    t = clip.history - 1
    assert not class_mask(DYNAMIC)[dec.static].any()
    keep = ~class_mask(DYNAMIC)[clip.semantics[t]]
    assert np.array_equal(dec.static[keep], clip.semantics[t][keep])
    assert len(dec.agents) > 0 and (dec.agents.frame == t).all() and class_mask(DYNAMIC)[dec.agents.cls].all()
    assert dec.origin == "annotations"
    assert dec.ego.speed == pytest.approx(float(clip.ego_speed[t]))
    assert (dec.ego.x, dec.ego.y) == (float(clip.ego_poses[t, 0]), float(clip.ego_poses[t, 1]))


def test_clips_without_agent_annotations_use_the_occ3d_decomposition(tiny_dataset, monkeypatch) -> None:
    clip = tiny_dataset.load_clip(SOURCES["dynamic"])
    bare = type(clip)(**{**clip.__dict__, "agents": AgentTable.empty(), "instances": np.zeros_like(clip.instances)})
    table = clip.agents
    module = importlib.import_module("adr1.counterfactual.decompose")  # the package re-exports a function of that name
    monkeypatch.setattr(module, "decompose_instances", lambda semantics, grid, frame_dt: (clip.instances, table))
    dec = decompose(bare)
    assert dec.origin == "occ3d_instances" and len(dec.agents) == len(clip.agents.at_frame(clip.history - 1))
    monkeypatch.undo()
    real = decompose(bare)
    assert real.origin == "occ3d_instances" and len(real.agents) > 0 and real.instances.max() > 0


def test_targets_lie_where_their_mode_says(tiny_dataset) -> None:
    cfg = SynthesisConfig()
    clip = tiny_dataset.load_clip(SOURCES["static"])
    dec = decompose(clip)
    grid = clip.grid
    rng = np.random.default_rng(0)
    surface = surface_class(dec.static)
    solid = body_obstacle_columns(dec.static, grid)
    for target in candidate_targets(dec, "offroad", grid, cfg, clip.future, 0.5, rng):
        i, j = (int(grid.index_of(target.point[a], a)) for a in (0, 1))
        assert class_mask(NON_DRIVABLE)[surface[i, j]] and not solid[i, j]
        cx, cy = grid.xy_centers()
        drivable = class_mask(DRIVABLE)[surface]
        gap = np.hypot(cx[drivable] - target.point[0], cy[drivable] - target.point[1]).min()
        assert cfg.offroad_depth[0] - 1e-9 <= gap <= cfg.offroad_depth[1] + 1e-9
    statics = candidate_targets(dec, "static", grid, cfg, clip.future, 0.5, rng)
    assert statics
    for target in statics:
        i, j = (int(grid.index_of(target.point[a], a)) for a in (0, 1))
        assert solid[i, j]
    dclip = tiny_dataset.load_clip(SOURCES["dynamic"])
    ddec = decompose(dclip)
    for target in candidate_targets(ddec, "dynamic", grid, cfg, dclip.future, 0.5, rng):
        row = ddec.agents.select(ddec.agents.id == target.agent_id)
        expect = row.center[0, :2] + row.velocity[0] * target.impact_frame * 0.5
        assert np.allclose(target.point, expect, atol=1e-5)
        assert 1 <= target.impact_frame <= dclip.future


def test_body_base_follows_the_drivable_surface() -> None:
    grid = TINY
    semantics = np.full((3, *grid.shape), FREE, dtype=np.uint8)
    semantics[:, :, :, 0] = 11
    # Frame 1: a ramp one voxel up under the ego; frame 2: only sidewalk under the ego.
    semantics[1, 45:60, 45:55, 0] = FREE
    semantics[1, 45:60, 45:55, 1] = 11
    semantics[2, 40:65, 40:60, 0] = 13
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    base = drivable_base_z(semantics, grid, poses)
    assert np.allclose(base, [-0.6, -0.6 + 0.8, -0.6 + 0.8])


def test_judge_rules() -> None:
    assert judge("dynamic", FailureFrames(dynamic=6, static=None, offroad=5)) is None
    assert judge("dynamic", FailureFrames(dynamic=6, static=None, offroad=5), allow_offroad_before_collision=False) == "wrong_failure_first"
    assert judge("dynamic", FailureFrames(dynamic=6, static=6, offroad=None)) == "wrong_failure_first"
    assert judge("static", FailureFrames(dynamic=7, static=6, offroad=None)) is None
    assert judge("offroad", FailureFrames(dynamic=None, static=5, offroad=5)) == "wrong_failure_first"
    assert judge("offroad", FailureFrames(dynamic=None, static=6, offroad=5)) is None
    assert judge("offroad", FailureFrames(dynamic=None, static=None, offroad=None)) == "not_reached"


def test_no_target_is_counted(tiny_dataset) -> None:
    clip = tiny_dataset.load_clip(SOURCES["dynamic"])
    lonely = type(clip)(**{**clip.__dict__, "agents": AgentTable.empty()})
    semantics = clip.semantics.copy()
    semantics[class_mask(DYNAMIC)[semantics]] = FREE
    lonely.semantics = semantics
    attempt = synthesize_clip(lonely, "dynamic", seed=0)
    assert attempt.clip is None and attempt.rejections == {"no_target": 1}
    assert ego_state(clip) == decompose(clip).ego and isinstance(ego_state(clip), EgoState)


def test_occ3d_instance_decomposition_feeds_dynamic_targets(tiny_dataset) -> None:
    """With the Occ3D importer's DBSCAN decomposition, a clip stripped of its annotations still yields a collision."""
    clip = tiny_dataset.load_clip(SOURCES["dynamic"])
    bare = type(clip)(**{**clip.__dict__, "agents": AgentTable.empty(), "instances": np.zeros_like(clip.instances)})
    dec = decompose(bare)
    assert dec.origin == "occ3d_instances" and len(dec.agents) > 0
    attempt = synthesize_clip(bare, "dynamic", seed=5, decomposition=dec)
    assert attempt.clip is not None and attempt.clip.failure.type == "dynamic"
