"""Checks that a :class:`Clip` or :class:`Scenario` is well formed before it is used or stored.

Every check raises :class:`ClipValidationError` with a message that starts with ``where``
(a file path or a description of the clip) and names the offending field, so a bad item is
found at the boundary (on save and on load) rather than deep inside a training step.
Units and frames are those of :mod:`adr1.data.clip`: metres, radians and m/s in the
clip's anchor frame.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from adr1.data.clip import COMMANDS, FAILURE_TYPES, FRAME_DT, PLAN_POSES, SIM_DT, AgentTable, Clip, Failure, Scenario
from adr1.errors import Adr1Error
from adr1.occupancy.classes import check_class_ids
from adr1.occupancy.grid import GridSpec

SCENARIO_FUTURE_STEPS = round(PLAN_POSES * FRAME_DT / SIM_DT)
"""40: the last 10 Hz step of a scenario's agent futures (4 s); steps run 0 (= t) .. 40."""

AGENT_COLUMNS: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "frame": (np.dtype(np.int32), ()),
    "id": (np.dtype(np.int32), ()),
    "cls": (np.dtype(np.uint8), ()),
    "center": (np.dtype(np.float32), (3,)),
    "size": (np.dtype(np.float32), (3,)),
    "yaw": (np.dtype(np.float32), ()),
    "velocity": (np.dtype(np.float32), (2,)),
}
"""dtype and trailing shape of each :class:`AgentTable` column (each has N rows first)."""


class ClipValidationError(Adr1Error, ValueError):
    """A clip or scenario breaks the data model; the message names where and the field."""


def _fail(where: str, name: str, problem: str) -> ClipValidationError:
    return ClipValidationError(f"{where}: field {name!r} {problem}")


def _shape_text(dtype: np.dtype | str, shape: tuple[Any, ...]) -> str:
    return f"{np.dtype(dtype).name}[{', '.join(str(s) for s in shape)}]"


def _check_array(where: str, name: str, value: Any, dtype: np.dtype | type, shape: tuple[int | str, ...]) -> np.ndarray:
    """Check ``value`` is an ndarray of ``dtype`` whose axes match ``shape`` (a ``str`` axis is free)."""
    want = np.dtype(dtype)
    if not isinstance(value, np.ndarray):
        raise _fail(where, name, f"must be a numpy array {_shape_text(want, shape)}, got {type(value).__name__}")
    ok_shape = value.ndim == len(shape) and all(isinstance(s, str) or s == n for s, n in zip(shape, value.shape))
    if value.dtype != want or not ok_shape:
        raise _fail(where, name, f"must be {_shape_text(want, shape)}, got {_shape_text(value.dtype, value.shape)}")
    return value


def _check_float_array(where: str, name: str, value: Any, shape: tuple[int | str, ...]) -> np.ndarray:
    """Check ``value`` is a finite float32 or float64 ndarray whose axes match ``shape``."""
    if not isinstance(value, np.ndarray) or value.dtype not in (np.float32, np.float64):
        got = _shape_text(value.dtype, value.shape) if isinstance(value, np.ndarray) else type(value).__name__
        raise _fail(where, name, f"must be a float32 or float64 array [{', '.join(str(s) for s in shape)}], got {got}")
    _check_array(where, name, value, value.dtype, shape)
    _check_finite(where, name, value)
    return value


def _check_finite(where: str, name: str, value: np.ndarray) -> None:
    if value.size and not np.isfinite(value).all():
        bad = np.argwhere(~np.isfinite(value))[0]
        raise _fail(where, name, f"contains NaN or infinite values (first at index {tuple(int(i) for i in bad)})")


def _check_number(where: str, name: str, value: Any, low: float | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value):
        raise _fail(where, name, f"must be a finite number, got {value!r}")
    if low is not None and value < low:
        raise _fail(where, name, f"must be >= {low}, got {value!r}")


def validate_agent_table(table: Any, where: str, name: str, frames: tuple[int, int]) -> None:
    """Check an :class:`AgentTable`: column dtypes and shapes, one length, finite values.

    ``frames = (lo, hi)`` is the inclusive range allowed for the ``frame`` column (clip frame
    indices, or 10 Hz steps for scenario futures). Also checks class ids (0..17), non-negative
    sizes and that no ``(frame, id)`` pair appears twice.
    """
    if not isinstance(table, AgentTable):
        raise _fail(where, name, f"must be an AgentTable, got {type(table).__name__}")
    lengths = {}
    for column, (dtype, tail) in AGENT_COLUMNS.items():
        value = getattr(table, column)
        _check_array(where, f"{name}.{column}", value, dtype, ("N", *tail))
        lengths[column] = value.shape[0]
    if len(set(lengths.values())) != 1:
        raise _fail(where, name, f"has columns of different lengths: {lengths}")
    for column in ("center", "size", "yaw", "velocity"):
        _check_finite(where, f"{name}.{column}", getattr(table, column))
    if len(table) == 0:
        return
    try:
        check_class_ids(table.cls, f"{where}: field '{name}.cls'")
    except ValueError as err:
        raise ClipValidationError(str(err)) from None
    lo, hi = frames
    if int(table.frame.min()) < lo or int(table.frame.max()) > hi:
        raise _fail(where, f"{name}.frame", f"must lie in {lo}..{hi}, got {int(table.frame.min())}..{int(table.frame.max())}")
    if (table.size < 0).any():
        raise _fail(where, f"{name}.size", "contains negative box sizes")
    order = np.lexsort((table.id, table.frame))
    frame, ident = table.frame[order], table.id[order]
    repeated = (frame[1:] == frame[:-1]) & (ident[1:] == ident[:-1])
    if repeated.any():
        k = int(np.argmax(repeated))
        raise _fail(where, name, f"has more than one row for frame {int(frame[k])}, id {int(ident[k])}")


def validate_clip(clip: Any, where: str) -> None:
    """Raise :class:`ClipValidationError` naming ``where`` and the field unless ``clip`` is well formed.

    Checks: the volume arrays ``semantics`` uint8, ``ego`` / ``valid`` bool and ``instances``
    int32 are all ``[T, *grid.shape]`` with one T >= 2; class ids are 0..17 and instance ids
    >= 0; ``ego_poses`` float32[T, 3], ``ego_speed`` / ``ego_accel`` float32[T] and ``route``
    float32[N, 2] are finite; ``history`` is in 1..T-1; ``command`` is in ``COMMANDS``;
    ``speed_limit`` (m/s) is finite and >= 0; a ``failure`` has a failure type (``none`` is
    spelt ``failure=None``), a frame in the future (history..T-1) and a finite target (x, y);
    the agent table is consistent with frames 0..T-1.
    """
    if not isinstance(clip, Clip):
        raise ClipValidationError(f"{where}: expected a Clip, got {type(clip).__name__}")
    if not isinstance(clip.id, str) or not clip.id:
        raise _fail(where, "id", f"must be a non-empty string, got {clip.id!r}")
    if not isinstance(clip.source, str):
        raise _fail(where, "source", f"must be a string, got {clip.source!r}")
    if not isinstance(clip.tags, (tuple, list)) or not all(isinstance(t, str) for t in clip.tags):
        raise _fail(where, "tags", f"must be a tuple of strings, got {clip.tags!r}")
    if not isinstance(clip.grid, GridSpec):
        raise _fail(where, "grid", f"must be a GridSpec, got {type(clip.grid).__name__}")
    if not isinstance(clip.semantics, np.ndarray):
        raise _fail(where, "semantics", f"must be a numpy array, got {type(clip.semantics).__name__}")
    frames: int | str = clip.semantics.shape[0] if clip.semantics.ndim == 4 else "T"
    for name, dtype in (("semantics", np.uint8), ("ego", np.bool_), ("valid", np.bool_), ("instances", np.int32)):
        _check_array(where, name, getattr(clip, name), dtype, (frames, *clip.grid.shape))
    t: int = clip.semantics.shape[0]
    if clip.num_frames < 2:
        raise _fail(where, "semantics", f"must hold at least 2 frames (history and future), got {clip.num_frames}")
    try:
        check_class_ids(clip.semantics, f"{where}: field 'semantics'")
    except ValueError as err:
        raise ClipValidationError(str(err)) from None
    if clip.instances.size and int(clip.instances.min()) < 0:
        raise _fail(where, "instances", f"holds negative ids (min {int(clip.instances.min())}); 0 means none")
    for name, shape in (("ego_poses", (t, 3)), ("ego_speed", (t,)), ("ego_accel", (t,)), ("route", ("N", 2))):
        _check_array(where, name, getattr(clip, name), np.float32, shape)
        _check_finite(where, name, getattr(clip, name))
    if isinstance(clip.history, bool) or not isinstance(clip.history, (int, np.integer)) or not 1 <= clip.history <= t - 1:
        raise _fail(where, "history", f"must be an integer in 1..{t - 1} (T = {t}), got {clip.history!r}")
    if clip.command not in COMMANDS:
        raise _fail(where, "command", f"must be one of {COMMANDS}, got {clip.command!r}")
    _check_number(where, "speed_limit", clip.speed_limit, low=0.0)
    if not clip.speed_limit > 0:
        raise _fail(where, "speed_limit", f"must be positive (m/s), got {clip.speed_limit!r}")
    if clip.route.shape[0] < 2 or not np.any(np.abs(np.diff(clip.route, axis=0)) > 0):
        raise _fail(where, "route", f"needs at least two distinct points, got {clip.route.shape[0]} point(s)")
    if clip.failure is not None:
        failure = clip.failure
        if not isinstance(failure, Failure):
            raise _fail(where, "failure", f"must be None or a Failure, got {type(failure).__name__}")
        if failure.type not in FAILURE_TYPES[1:]:
            raise _fail(where, "failure.type", f"must be one of {FAILURE_TYPES[1:]} (a safe clip has failure=None), got {failure.type!r}")
        if (
            isinstance(failure.frame, bool)
            or not isinstance(failure.frame, (int, np.integer))
            or not clip.history <= failure.frame <= t - 1
        ):
            raise _fail(where, "failure.frame", f"must be a future frame in {clip.history}..{t - 1}, got {failure.frame!r}")
        if not isinstance(failure.target, (tuple, list)) or len(failure.target) != 2:
            raise _fail(where, "failure.target", f"must be an (x, y) pair in metres, got {failure.target!r}")
        for axis, value in zip("xy", failure.target):
            _check_number(where, f"failure.target.{axis}", value)
    validate_agent_table(clip.agents, where, "agents", (0, t - 1))


def validate_scenario(scenario: Any, where: str) -> None:
    """Raise :class:`ClipValidationError` naming ``where`` and the field unless ``scenario`` is well formed.

    Checks the clip (:func:`validate_clip`); ``drivable`` is a shapely geometry and ``lanes``
    a list of them; ``lane_centerlines`` is a list of finite float32/float64 [N, 2] arrays;
    ``agent_futures`` is a consistent agent table on 10 Hz steps 0..40 and ``static_objects``
    one on step 0; ``expert_trajectory`` is a finite float32/float64 [8, 3] array of
    ``(x, y, yaw)`` poses at 0.5 s.
    """
    if not isinstance(scenario, Scenario):
        raise ClipValidationError(f"{where}: expected a Scenario, got {type(scenario).__name__}")
    validate_clip(scenario.clip, where)
    if not isinstance(scenario.drivable, shapely.Geometry):
        raise _fail(where, "drivable", f"must be a shapely geometry, got {type(scenario.drivable).__name__}")
    if not isinstance(scenario.lanes, (list, tuple)):
        raise _fail(where, "lanes", f"must be a list of shapely geometries, got {type(scenario.lanes).__name__}")
    for i, lane in enumerate(scenario.lanes):
        if not isinstance(lane, shapely.Geometry):
            raise _fail(where, f"lanes[{i}]", f"must be a shapely geometry, got {type(lane).__name__}")
    if not isinstance(scenario.lane_centerlines, (list, tuple)):
        raise _fail(where, "lane_centerlines", f"must be a list of float[N, 2] arrays, got {type(scenario.lane_centerlines).__name__}")
    for i, line in enumerate(scenario.lane_centerlines):
        _check_float_array(where, f"lane_centerlines[{i}]", line, ("N", 2))
    validate_agent_table(scenario.agent_futures, where, "agent_futures", (0, SCENARIO_FUTURE_STEPS))
    validate_agent_table(scenario.static_objects, where, "static_objects", (0, 0))
    _check_float_array(where, "expert_trajectory", scenario.expert_trajectory, (PLAN_POSES, 3))
