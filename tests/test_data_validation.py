"""validate_clip / validate_scenario / driving_command: each bad field gives a named error."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from adr1.data import AgentTable, ClipValidationError, Failure, driving_command, validate_clip, validate_scenario
from helpers.data_clips import GRID, T, make_clip, make_scenario


def test_good_clip_and_scenario_pass_untouched() -> None:
    clip, failing, scenario = make_clip(), make_clip(failure=Failure("static", 6, (2.0, -1.0))), make_scenario()
    before = [item.semantics.copy() for item in (clip, failing, scenario.clip)]
    assert validate_clip(clip, "here") is None and validate_clip(failing, "here") is None
    assert validate_scenario(scenario, "here") is None
    assert all(np.array_equal(item.semantics, b) for item, b in zip((clip, failing, scenario.clip), before))  # validation only reads


@pytest.mark.parametrize(
    ("offset", "command"),
    [(2.5, "left"), (2.0, "straight"), (0.0, "straight"), (-2.0, "straight"), (-2.01, "right"), (-30.0, "right")],
)
def test_driving_command_navsim_rule(offset: float, command: str) -> None:
    assert driving_command(offset) == command


def test_driving_command_rejects_nan() -> None:
    with pytest.raises(ValueError, match="NaN"):
        driving_command(float("nan"))


def _bad(clip, field: str, *words: str) -> None:
    with pytest.raises(ClipValidationError) as info:
        validate_clip(clip, "file x.npz")
    message = str(info.value)
    assert message.startswith("file x.npz:"), message
    assert f"'{field}'" in message, message
    for word in words:
        assert word in message, message


def test_wrong_volume_shapes() -> None:
    clip = make_clip()
    _bad(dataclasses.replace(clip, semantics=clip.semantics[..., :3]), "semantics", "uint8[10, 8, 8, 4]")
    _bad(dataclasses.replace(clip, ego=clip.ego[:9]), "ego", "bool[10, 8, 8, 4]", "[9, 8, 8, 4]")
    _bad(dataclasses.replace(clip, valid=clip.valid[0]), "valid")
    _bad(dataclasses.replace(clip, instances=clip.instances[:, :, :7]), "instances")


def test_wrong_dtypes() -> None:
    clip = make_clip()
    _bad(dataclasses.replace(clip, semantics=clip.semantics.astype(np.int64)), "semantics", "uint8", "int64")
    _bad(dataclasses.replace(clip, ego=clip.ego.astype(np.uint8)), "ego", "bool")
    _bad(dataclasses.replace(clip, instances=clip.instances.astype(np.int64)), "instances", "int32")
    _bad(dataclasses.replace(clip, ego_poses=clip.ego_poses.astype(np.float64)), "ego_poses", "float32[10, 3]", "float64")
    _bad(dataclasses.replace(clip, ego_speed=clip.ego_speed.tolist()), "ego_speed", "numpy array")


def test_wrong_vector_shapes() -> None:
    clip = make_clip()
    _bad(dataclasses.replace(clip, ego_poses=clip.ego_poses[:, :2]), "ego_poses", "[10, 2]")
    _bad(dataclasses.replace(clip, ego_accel=clip.ego_accel[:5]), "ego_accel")
    _bad(dataclasses.replace(clip, route=clip.route[:, 0]), "route", "float32[N, 2]")


def test_class_id_18_is_rejected() -> None:
    clip = make_clip()
    clip.semantics[3, 1, 1, 1] = 18
    _bad(clip, "semantics", "[18]", "0..17")


def test_negative_instance_id() -> None:
    clip = make_clip()
    clip.instances[0, 0, 0, 0] = -1
    _bad(clip, "instances", "negative")


@pytest.mark.parametrize("field", ["ego_poses", "ego_speed", "ego_accel", "route"])
def test_nan_and_inf_in_vectors(field: str) -> None:
    for value in (np.nan, np.inf):
        clip = make_clip()
        getattr(clip, field).flat[1] = value
        _bad(clip, field, "NaN or infinite", "index")


def test_nan_in_agent_fields() -> None:
    for column in ("center", "size", "yaw", "velocity"):
        clip = make_clip()
        getattr(clip.agents, column).flat[0] = np.nan
        _bad(clip, f"agents.{column}", "NaN")


def test_history_command_speed_limit() -> None:
    clip = make_clip()
    _bad(dataclasses.replace(clip, history=0), "history", "1..9")
    _bad(dataclasses.replace(clip, history=T), "history")
    _bad(dataclasses.replace(clip, command="uturn"), "command", "uturn")
    _bad(dataclasses.replace(clip, speed_limit=float("nan")), "speed_limit")
    _bad(dataclasses.replace(clip, speed_limit=-1.0), "speed_limit")


def test_failure_checks() -> None:
    _bad(make_clip(failure=Failure("flying", 6, (0.0, 0.0))), "failure.type", "flying")  # type: ignore[arg-type]
    _bad(make_clip(failure=Failure("none", 6, (0.0, 0.0))), "failure.type", "failure=None")
    _bad(make_clip(failure=Failure("offroad", 3, (0.0, 0.0))), "failure.frame", "4..9")  # a history frame
    _bad(make_clip(failure=Failure("offroad", T, (0.0, 0.0))), "failure.frame")
    _bad(make_clip(failure=Failure("dynamic", 5, (0.0, float("inf")))), "failure.target.y")
    _bad(make_clip(failure={"type": "static"}), "failure", "Failure")  # type: ignore[arg-type]
    validate_clip(make_clip(failure=Failure("dynamic", 4, (1.0, 2.0))), "first future frame is allowed")
    validate_clip(make_clip(failure=Failure("dynamic", T - 1, (1.0, 2.0))), "last frame is allowed")


def test_agent_table_consistency() -> None:
    clip = make_clip()
    agents = clip.agents
    _bad(dataclasses.replace(clip, agents=dataclasses.replace(agents, yaw=agents.yaw[:-1])), "agents", "different lengths")
    _bad(dataclasses.replace(clip, agents=dataclasses.replace(agents, center=agents.center[:, :2])), "agents.center")
    _bad(dataclasses.replace(clip, agents=dataclasses.replace(agents, cls=agents.cls.astype(np.int32))), "agents.cls", "uint8")
    high = agents.frame.copy()
    high[-1] = T
    _bad(dataclasses.replace(clip, agents=dataclasses.replace(agents, frame=high)), "agents.frame", "0..9")
    bad_cls = agents.cls.copy()
    bad_cls[0] = 18
    _bad(dataclasses.replace(clip, agents=dataclasses.replace(agents, cls=bad_cls)), "agents.cls", "[18]")
    twice = agents.id.copy()
    twice[1] = 1  # frame 0 now holds id 1 twice
    _bad(dataclasses.replace(clip, agents=dataclasses.replace(agents, id=twice)), "agents", "frame 0, id 1")
    validate_clip(dataclasses.replace(clip, agents=AgentTable.empty()), "an empty table is fine")


def test_grid_and_id_fields() -> None:
    clip = make_clip()
    _bad(dataclasses.replace(clip, id=""), "id")
    _bad(dataclasses.replace(clip, grid=GRID.to_dict()), "grid", "GridSpec")
    _bad(dataclasses.replace(clip, tags=("a", 3)), "tags")


def _bad_scenario(scenario, field: str, *words: str) -> None:
    with pytest.raises(ClipValidationError) as info:
        validate_scenario(scenario, "scn.npz")
    message = str(info.value)
    assert message.startswith("scn.npz:") and f"'{field}'" in message, message
    for word in words:
        assert word in message, message


def test_scenario_checks() -> None:
    scenario = make_scenario()
    _bad_scenario(dataclasses.replace(scenario, expert_trajectory=scenario.expert_trajectory[:7]), "expert_trajectory", "[8, 3]")
    nan_expert = scenario.expert_trajectory.copy()
    nan_expert[2, 1] = np.nan
    _bad_scenario(dataclasses.replace(scenario, expert_trajectory=nan_expert), "expert_trajectory", "NaN", "(2, 1)")
    late = scenario.agent_futures.frame.copy()
    late[-1] = 41
    _bad_scenario(
        dataclasses.replace(scenario, agent_futures=dataclasses.replace(scenario.agent_futures, frame=late)), "agent_futures.frame", "0..40"
    )
    short = dataclasses.replace(scenario.agent_futures, velocity=scenario.agent_futures.velocity[:3])
    _bad_scenario(dataclasses.replace(scenario, agent_futures=short), "agent_futures", "different lengths")
    moved = dataclasses.replace(scenario.static_objects, frame=np.ones(1, np.int32))
    _bad_scenario(dataclasses.replace(scenario, static_objects=moved), "static_objects.frame", "0..0")
    _bad_scenario(dataclasses.replace(scenario, lanes=[scenario.lanes[0], "lane"]), "lanes[1]", "shapely")
    _bad_scenario(dataclasses.replace(scenario, drivable=None), "drivable")
    _bad_scenario(dataclasses.replace(scenario, lane_centerlines=[np.zeros((3, 3))]), "lane_centerlines[0]", "[N, 2]")
    bad_clip = dataclasses.replace(scenario.clip, command="north")
    _bad_scenario(dataclasses.replace(scenario, clip=bad_clip), "command")
