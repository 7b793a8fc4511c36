"""Tests of adr1.viz.plans (plan-comparison PNG / GIF, first failures) and adr1.viz.zoom_to_points."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import shapely

from adr1.data.clip import AgentTable, Scenario
from adr1.data.store import DatasetStore
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import CLASS_ID
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.occupancy.grid import TINY
from adr1.planning.tracking import track_trajectories
from adr1.viz import (
    plan_comparison_gif,
    plan_comparison_png,
    plan_failure,
    zoom_to_points,
)
from adr1.viz.clip_views import DPI
from adr1.viz.plans import (
    FIGURE_INCHES,
    PLAN_COLORS,
    plan_comparison_figure,
    true_boxes,
)

PNG_SHAPE = (round(FIGURE_INCHES[1] * DPI), round(FIGURE_INCHES[0] * DPI), 3)


@pytest.fixture(scope="module")
def scenario(tiny_dataset: DatasetStore) -> Scenario:
    first = next(e for e in tiny_dataset.entries() if e["kind"] == "scenario")
    return tiny_dataset.load(first["id"])


def expert_and_shifted(scenario: Scenario, dy: float = 1.5) -> dict[str, np.ndarray]:
    expert = np.asarray(scenario.expert_trajectory, dtype=np.float64)
    return {"expert copy": expert, f"shifted {dy:+.1f} m": expert + np.array([0.0, dy, 0.0])}


def with_barrier_on_expert_path(scenario: Scenario, pose_index: int = 3) -> tuple[Scenario, np.ndarray]:
    """The scenario with every other object removed and one 1 m x 1 m barrier at the expert's box centre at pose 3."""
    centre = NAVSIM_EGO.box_centers(np.asarray(scenario.expert_trajectory[pose_index], dtype=np.float64))
    barrier = AgentTable(
        frame=np.zeros(1, np.int32),
        id=np.array([-1], np.int32),
        cls=np.array([CLASS_ID["barrier"]], np.uint8),
        center=np.array([[centre[0], centre[1], 0.5]], np.float32),
        size=np.array([[1.0, 1.0, 1.0]], np.float32),
        yaw=np.zeros(1, np.float32),
        velocity=np.zeros((1, 2), np.float32),
    )
    return replace(scenario, agent_futures=AgentTable.empty(), static_objects=barrier), centre


def test_png_of_expert_and_shifted_plans(scenario: Scenario, tmp_path: Path) -> None:
    out = plan_comparison_png(scenario, expert_and_shifted(scenario), tmp_path / "plans" / "compare.png", title="two plans")
    assert out == tmp_path / "plans" / "compare.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = iio.imread(out)[..., :3]
    assert image.shape == PNG_SHAPE
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50  # a map, not a blank page
    # both plan colours are drawn
    for colour in PLAN_COLORS[:2]:
        rgb = np.round(np.asarray(colour) * 255)
        assert (np.abs(image.astype(int) - rgb).sum(axis=-1) <= 6).sum() > 50
    assert [p.name for p in out.parent.iterdir()] == ["compare.png"]


def test_bad_plans_are_clear_errors(scenario: Scenario, tmp_path: Path) -> None:
    good = np.asarray(scenario.expert_trajectory, dtype=np.float64)
    nan = good.copy()
    nan[2, 1] = np.nan
    cases = [
        ({"nan plan": nan}, r"plan 'nan plan'.*pose 2 field y is NaN"),
        ({"short": good[:, :2]}, r"plan 'short'.*shape \(8, 2\)"),
        ({"batched": good[None]}, r"plan 'batched'.*shape \(1, 8, 3\)"),
        ({"few poses": good[:5]}, r"plan 'few poses'.*shape \(5, 3\)"),
        ({}, "at least one plan"),
        ({"": good}, "non-empty strings"),
        ({f"p{n}": good for n in range(len(PLAN_COLORS) + 1)}, "at most"),
    ]
    for plans, message in cases:
        with pytest.raises(ValueError, match=message):
            plan_comparison_png(scenario, plans, tmp_path / "bad.png")
    with pytest.raises(ValueError, match=r"frame must be a clip frame index 3 \(t\) \.\. 9"):
        plan_comparison_png(scenario, {"expert": good}, tmp_path / "bad.png", frame=2)
    assert not list(tmp_path.iterdir())


def test_failures_offroad_and_collision(scenario: Scenario) -> None:
    expert = np.asarray(scenario.expert_trajectory, dtype=np.float64)
    far_left = expert + np.array([0.0, 30.0, 0.0])
    found = plan_failure(scenario, {"expert": expert, "far left": far_left})
    assert found["expert"] is None  # the world's expert is safe by construction
    off = found["far left"]
    assert off is not None and off.kind == "off-road"
    # the tracked ego swings towards a plan 30 m to the left and leaves the road of the tiny world
    assert 0 < off.step < 41
    corners = NAVSIM_EGO.footprint_corners(off.pose)
    assert not shapely.contains_xy(scenario.drivable, corners[:, 0], corners[:, 1]).all()

    blocked, centre = with_barrier_on_expert_path(scenario)
    hit = plan_failure(blocked, {"expert": expert})["expert"]
    assert hit is not None and hit.kind == "collision"
    # first contact: the footprint at that 10 Hz state meets the barrier, the one before does not
    now = scenario.clip.history - 1
    states = track_trajectories(expert, float(scenario.clip.ego_speed[now]), float(scenario.clip.ego_accel[now])).poses[0]
    box = shapely.Polygon(rectangle_corners(centre[0], centre[1], 0.0, 1.0, 1.0))
    touches = [shapely.Polygon(NAVSIM_EGO.footprint_corners(p)).intersects(box) for p in states]
    assert hit.step == touches.index(True) and hit.step <= 20
    assert hit.time == pytest.approx(0.1 * hit.step)

    # the default frame is the first clip frame at or after the first plan's failure
    fig = plan_comparison_figure(blocked, {"expert": expert, "far left": far_left})
    frame = blocked.clip.history - 1 + math.ceil(hit.step / 5)
    assert f"frame {frame} " in fig.axes[0].get_title()
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert f"expert — collision t+{hit.time:.1f} s" in legend and f"far left — off-road t+{off.time:.1f} s" in legend
    assert "first failure" in legend
    # without failures: the last frame, and no failure entry
    fig = plan_comparison_figure(scenario, {"expert": expert})
    assert f"frame {scenario.clip.num_frames - 1} " in fig.axes[0].get_title()
    assert "first failure" not in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_true_boxes_hold_agents_and_statics(scenario: Scenario) -> None:
    boxes = true_boxes(scenario, 10)
    assert len(boxes) == len(scenario.agent_futures.at_frame(10)) + len(scenario.static_objects)
    assert set(scenario.static_objects.id.tolist()) <= set(boxes.id.tolist())


def test_gif_steps_through_the_future(scenario: Scenario, tmp_path: Path) -> None:
    out = plan_comparison_gif(scenario, expert_and_shifted(scenario), tmp_path / "compare.gif")
    frames = iio.imread(out, index=None)
    clip = scenario.clip
    assert frames.shape[:3] == (clip.num_frames - clip.history + 1, *PNG_SHAPE[:2])
    assert not np.array_equal(frames[0], frames[-1])


def test_zoom_to_points() -> None:
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    zoom_to_points(ax, np.array([[0.0, 0.0], [10.0, 0.0]]), TINY)
    # centre (5, 0); half side max(12, 5 + 6) = 12; y is the horizontal axis, inverted
    assert ax.get_xlim() == (12.0, -12.0) and ax.get_ylim() == (-7.0, 17.0)
    zoom_to_points(ax, np.array([[38.0, -39.0]]), TINY, margin=1.0, min_half=4.0)
    assert ax.get_xlim() == (-35.0, -40.0) and ax.get_ylim() == (34.0, 40.0)  # clipped to the grid
    with pytest.raises(ValueError, match="finite"):
        zoom_to_points(ax, np.array([[np.nan, 0.0]]), TINY)
