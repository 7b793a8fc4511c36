"""Measured equivalence of adr1's PDM pipeline with NAVSIM v1.1's own code (tracker, comfort, full PDM score).

NAVSIM is never a dependency of adr1: this script runs itself a second time under a separate
Python (``--navsim-python``, a venv with numpy scipy shapely pyquaternion geopandas ..., the
packages NAVSIM v1.1 imports) with the navsim v1.1 and nuplan-devkit v1.2 source folders on its PYTHONPATH
(``--navsim-root``, ``--nuplan-root``, e.g. ``git archive`` of the tags into /tmp). That worker
imports only numpy and NAVSIM.

What is compared, on the same plans and initial ego states:

1. **Tracker**: NAVSIM's ``transform_trajectory`` + ``get_trajectory_as_array`` (10 Hz reference)
   + ``PDMSimulator.simulate_proposals`` against :func:`adr1.planning.tracking.track_trajectories`
   — every tracked state (x, y, heading, speed, acceleration, steering angle) at 41 steps.
2. **Comfort**: NAVSIM's ``ego_is_comfortable`` on its tracked states against
   :func:`adr1.planning.comfort.comfort_checks` on ours.
3. **PDM score**: per plan, NAVSIM's ``PDMScorer.score_proposals`` on [reference, plan] (as
   ``navsim.evaluate.pdm_score`` does, the reference being our rule-based planner's plan
   where NAVSIM has PDM-Closed's) in a NAVSIM observation, drivable-area map and centreline
   built from the same :class:`~adr1.planning.scene.PDMScene`, against
   :func:`adr1.planning.pdm.score_trajectories`.

Plan families: on every scenario of ``--data`` the expert, constant velocity, the rule-based
plan, the expert retimed (×0.5 .. ×1.5), shifted sideways, noisy, braking hard along its path
(−4, −6, −9 m/s² to a standstill), standstill, reversing, left and right U-turns and an
impossible 10 m jump; without a scene (tracker and comfort only) a sweep of brakes to
standstill (1..20 m/s, −2..−8 m/s², the ego already braking at 0, −2 or −4 m/s²) and random
smooth plans from random initial states (speeds −3..20 m/s).

Usage (from the repository root, adr1's Python)::

    python benchmarks/navsim_equivalence.py --data /tmp/trk_data --navsim-root /tmp/navsim-src/navsim \\
        --nuplan-root /tmp/navsim-src/nuplan --navsim-python /tmp/navsim-venv/bin/python \\
        --out docs/benchmarks/navsim_equivalence.md
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from report import command_line, load_average, machine_line, report_text, write_report

STATE_NAMES = ("x", "y", "heading", "speed", "accel", "steering")
NAVSIM_COMFORT_ORDER = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")
"""The columns of NAVSIM's ``ego_is_comfortable`` (yaw acceleration before yaw rate, unlike ours)."""
PDMS_TOLERANCE = 1e-3
TIME_US = 1_600_000_000_000_000
"""µs: a log-like timestamp for the initial ego state, so NAVSIM's own time rounding is part of what is measured."""


# --- plans (adr1 side) -------------------------------------------------------------------------------


def _along(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses float[len(s), 3] at arc lengths ``s`` along the polyline through the origin and ``path`` float[8, 3]."""
    pts = np.concatenate([[[0.0, 0.0]], path[:, :2]])
    seg = np.diff(pts, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    if length.sum() < 1e-6:
        return np.zeros((len(s), 3))
    cum = np.concatenate([[0.0], np.cumsum(length)])
    s = np.clip(s, 0.0, cum[-1])
    x, y = np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    return np.stack([x, y, np.arctan2(seg[k, 1], seg[k, 0])], axis=1)


def scenario_plans(expert: np.ndarray, v0: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Named plans float[8, 3] for one scenario (see the module docstring)."""
    from adr1.planning.interface import PLAN_TIMES

    t = PLAN_TIMES
    knots_t, knots = np.concatenate([[0.0], t]), np.concatenate([np.zeros((1, 3)), expert])
    yaw = np.unwrap(knots[:, 2])
    plans: dict[str, np.ndarray] = {"expert": expert.copy(), "constant velocity": np.stack([max(v0, 0.0) * t, 0 * t, 0 * t], 1)}
    for f in (0.5, 0.8, 1.2, 1.5):
        ft = np.minimum(f * t, 4.0)
        plans[f"retimed x{f}"] = np.stack(
            [np.interp(ft, knots_t, knots[:, 0]), np.interp(ft, knots_t, knots[:, 1]), np.interp(ft, knots_t, yaw)], axis=1
        )
    blend = np.clip(t / 2.0, 0.0, 1.0)
    blend = blend * blend * (3 - 2 * blend)
    for d in (-3.0, -1.0, 1.0, 3.0):
        shifted = expert.copy()
        shifted[:, 0] -= d * blend * np.sin(expert[:, 2])
        shifted[:, 1] += d * blend * np.cos(expert[:, 2])
        plans[f"sideways {d:+.0f} m"] = shifted
    for i in range(2):
        plans[f"noisy {i}"] = expert + rng.normal(0.0, [0.3, 0.3, 0.05], size=(8, 3))
    for a in (4.0, 6.0, 9.0):
        ts = np.minimum(t, max(v0, 0.0) / a)
        plans[f"brake -{a:.0f}"] = _along(expert, max(v0, 0.0) * ts - 0.5 * a * ts**2)
    plans["standstill"] = np.zeros((8, 3))
    plans["reverse 1 m/s"] = np.stack([-1.0 * t, 0 * t, 0 * t], 1)
    plans["reverse 3 m/s"] = np.stack([-3.0 * t, 0 * t, 0 * t], 1)
    w = np.pi / 3
    r = max(v0, 3.0) / w
    for side in (1.0, -1.0):
        turn = np.stack([r * np.sin(w * t), side * r * (1 - np.cos(w * t)), side * w * t], 1)
        turn[:, 2] = np.arctan2(np.sin(turn[:, 2]), np.cos(turn[:, 2]))
        plans["U-turn " + ("left" if side > 0 else "right")] = turn
    plans["jump 10 m"] = expert + np.array([0.0, 10.0, 0.0])
    return plans


def sweep_plans(rng: np.random.Generator, n_random: int) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Scene-free plans: ``(family, plans float[N, 8, 3], v0 float[N], a0 float[N])``."""
    from adr1.planning.interface import PLAN_TIMES

    t = PLAN_TIMES
    family, plans, v0s, a0s = [], [], [], []
    for v0 in np.arange(1.0, 21.0):
        for a0 in (0.0, -2.0, -4.0):
            for a in (2.0, 3.0, 4.0, 4.05, 5.0, 6.0, 8.0):
                ts = np.minimum(t, v0 / a)
                plans.append(np.stack([v0 * ts - 0.5 * a * ts**2, 0 * t, 0 * t], 1))
                family.append(f"brake -{a:g} to standstill (start accel {a0:g})")
                v0s.append(v0)
                a0s.append(a0)
    for _ in range(n_random):
        v0 = rng.uniform(-3.0, 20.0)
        accel, yaw_rate, yaw_acc = rng.uniform(-6.0, 3.0), rng.uniform(-1.2, 1.2), rng.uniform(-0.6, 0.6)
        tt = np.linspace(0.0, 4.0, 401)
        v = np.maximum(v0 + accel * tt, 0.0) if v0 >= 0 else v0 + 0 * tt
        heading = yaw_rate * tt + 0.5 * yaw_acc * tt**2
        x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(heading[:-1]) * 0.01)])
        y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(heading[:-1]) * 0.01)])
        idx = np.round(t / 0.01).astype(int)
        plan = np.stack([x[idx], y[idx], heading[idx]], 1) + rng.normal(0.0, [0.05, 0.05, 0.01], size=(8, 3))
        plans.append(plan)
        family.append("random")
        v0s.append(v0)
        a0s.append(rng.uniform(-4.0, 3.0))
    return family, np.stack(plans), np.array(v0s), np.array(a0s)


def export_scene(scene, scenario, plans: np.ndarray, reference: np.ndarray, path: Path) -> None:
    """Write what NAVSIM's scorer needs of ``scene`` (objects as footprints, map as WKT) and the plans to ``path``."""
    import shapely

    objs = scene.objects
    steps, m = objs.present.shape
    corners = shapely.get_coordinates(objs.polygons.ravel()).reshape(steps, m, 5, 2)[:, :, :4] if m else np.zeros((steps, 0, 4, 2))
    np.savez(
        path,
        plans=plans,
        reference=reference,
        v0=scene.ego_speed,
        a0=scene.ego_accel,
        tokens=objs.tokens,
        agent=objs.agent,
        speed=objs.speed,
        present=objs.present,
        corners=corners,
        drivable=np.array([g.wkt for g in shapely.get_parts(scenario.drivable)]),
        lanes=np.array([lane.wkt for lane in scene.lanes], dtype=np.str_),
        route=np.asarray(scenario.clip.route, dtype=np.float64),
    )


# --- the NAVSIM worker (navsim's Python) ----------------------------------------------------------


def _navsim_initial(v0: float, a0: float):
    from nuplan.common.actor_state.ego_state import EgoState
    from nuplan.common.actor_state.state_representation import StateSE2, StateVector2D, TimePoint
    from nuplan.common.actor_state.vehicle_parameters import get_pacifica_parameters

    return EgoState.build_from_rear_axle(
        StateSE2(0.0, 0.0, 0.0),
        StateVector2D(float(v0), 0.0),
        StateVector2D(float(a0), 0.0),
        tire_steering_angle=0.0,
        time_point=TimePoint(TIME_US),
        vehicle_parameters=get_pacifica_parameters(),
    )


def _navsim_simulate(plans: np.ndarray, v0: float, a0: float) -> np.ndarray:
    """NAVSIM's simulated states float[B, 41, 11] of plans float[B, 8, 3] from one initial state."""
    from navsim.common.dataclasses import Trajectory
    from navsim.evaluate.pdm_score import get_trajectory_as_array, transform_trajectory
    from navsim.planning.simulation.planner.pdm_planner.simulation.pdm_simulator import PDMSimulator
    from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling

    ego = _navsim_initial(v0, a0)
    sampling = TrajectorySampling(num_poses=40, interval_length=0.1)
    refs = [get_trajectory_as_array(transform_trajectory(Trajectory(p), ego), sampling, ego.time_point) for p in plans]
    return PDMSimulator(sampling).simulate_proposals(np.stack(refs), ego)


def _navsim_comfort(states: np.ndarray) -> np.ndarray:
    from navsim.planning.simulation.planner.pdm_planner.scoring.pdm_comfort_metrics import ego_is_comfortable

    return ego_is_comfortable(states, np.arange(41) * 0.1)


def _navsim_score_scene(data: dict) -> dict[str, np.ndarray]:
    """NAVSIM's sub-scores of every plan of an exported scene, each scored beside the reference as pdm_score does."""
    import shapely
    from navsim.planning.simulation.planner.pdm_planner.observation.pdm_observation import PDMObservation
    from navsim.planning.simulation.planner.pdm_planner.observation.pdm_occupancy_map import PDMDrivableMap
    from navsim.planning.simulation.planner.pdm_planner.scoring.pdm_scorer import PDMScorer
    from navsim.planning.simulation.planner.pdm_planner.utils.pdm_enums import MultiMetricIndex, WeightedMetricIndex
    from navsim.planning.simulation.planner.pdm_planner.utils.pdm_path import PDMPath
    from nuplan.common.actor_state.agent import Agent
    from nuplan.common.actor_state.oriented_box import OrientedBox
    from nuplan.common.actor_state.scene_object import SceneObjectMetadata
    from nuplan.common.actor_state.state_representation import StateSE2, StateVector2D
    from nuplan.common.actor_state.static_object import StaticObject
    from nuplan.common.actor_state.tracked_objects import TrackedObjects
    from nuplan.common.actor_state.tracked_objects_types import TrackedObjectType
    from nuplan.common.maps.maps_datatypes import SemanticMapLayer
    from nuplan.planning.simulation.observation.observation_type import DetectionsTracks
    from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling

    sampling = TrajectorySampling(num_poses=40, interval_length=0.1)
    corners, present = data["corners"], data["present"]
    tracks = []
    for k in range(present.shape[0] + 1):
        step = min(k, present.shape[0] - 1)
        objects = []
        for j in np.flatnonzero(present[step]):
            c = corners[step, j]
            centre = c.mean(axis=0)
            front, side = c[0] - c[1], c[1] - c[2]
            box = OrientedBox(
                StateSE2(centre[0], centre[1], float(np.arctan2(front[1], front[0]))), float(np.hypot(*front)), float(np.hypot(*side)), 1.5
            )
            token = str(int(data["tokens"][j]))
            meta = SceneObjectMetadata(timestamp_us=TIME_US + k * 100_000, token=token, track_id=None, track_token=token)
            if data["agent"][j]:
                objects.append(Agent(TrackedObjectType.VEHICLE, box, StateVector2D(float(data["speed"][step, j]), 0.0), meta))
            else:
                objects.append(StaticObject(TrackedObjectType.GENERIC_OBJECT, box, meta))
        tracks.append(DetectionsTracks(TrackedObjects(objects)))
    observation = PDMObservation(sampling, sampling, map_radius=100.0, observation_sample_res=1)
    observation.update_detections_tracks(tracks)
    drivable = [shapely.from_wkt(w) for w in data["drivable"]]
    lanes = [shapely.from_wkt(w) for w in data["lanes"]]
    tokens = [f"drivable{i}" for i in range(len(drivable))] + [f"lane{i}" for i in range(len(lanes))]
    types = [SemanticMapLayer.ROADBLOCK] * len(drivable) + [SemanticMapLayer.LANE] * len(lanes)
    drivable_map = PDMDrivableMap(tokens, types, np.array(drivable + lanes, dtype=object))
    route = data["route"]
    heading = np.arctan2(np.diff(route[:, 1]), np.diff(route[:, 0]))
    centreline = PDMPath([StateSE2(x, y, h) for (x, y), h in zip(route, np.concatenate([heading, heading[-1:]]))])
    lane_ids = [f"lane{i}" for i in range(len(lanes))]

    states = _navsim_simulate(np.concatenate([data["reference"][None], data["plans"]]), float(data["v0"]), float(data["a0"]))
    scorer = PDMScorer(sampling)
    out = {k: [] for k in ("nc", "dac", "ttc", "comfort", "ep", "pdms")}
    for i in range(1, states.shape[0]):
        pdms = scorer.score_proposals(states[[0, i]], observation, centreline, lane_ids, drivable_map)
        out["nc"].append(scorer._multi_metrics[MultiMetricIndex.NO_COLLISION, 1])
        out["dac"].append(scorer._multi_metrics[MultiMetricIndex.DRIVABLE_AREA, 1])
        out["ttc"].append(scorer._weighted_metrics[WeightedMetricIndex.TTC, 1])
        out["comfort"].append(scorer._weighted_metrics[WeightedMetricIndex.COMFORTABLE, 1])
        out["ep"].append(scorer._weighted_metrics[WeightedMetricIndex.PROGRESS, 1])
        out["pdms"].append(pdms[1])
    return {"states": states[1:], **{k: np.asarray(v, dtype=np.float64) for k, v in out.items()}}


def worker(folder: Path) -> None:
    """Run NAVSIM on everything in ``folder`` (written by :func:`main`), writing ``*.navsim.npz`` beside it."""
    sweep = np.load(folder / "sweep.npz")
    sim = np.stack([_navsim_simulate(p[None], v, a)[0] for p, v, a in zip(sweep["plans"], sweep["v0"], sweep["a0"])])
    np.savez(folder / "sweep.navsim.npz", states=sim, comfort=_navsim_comfort(sim))
    for path in sorted(folder.glob("scene_*.npz")):
        if path.name.endswith(".navsim.npz"):
            continue
        with np.load(path) as npz:
            result = _navsim_score_scene({k: npz[k] for k in npz.files})
        np.savez(path.with_suffix(".navsim.npz"), **result, comfort_checks=_navsim_comfort(result["states"]))


# --- comparison (adr1 side) -----------------------------------------------------------------------


def _state_errors(ours, navsim: np.ndarray) -> np.ndarray:
    """float[N, 6]: max over the 41 steps of |ours − NAVSIM| per state (heading wrapped)."""
    v = np.sum(ours.velocity * np.stack([np.cos(ours.poses[..., 2]), np.sin(ours.poses[..., 2])], -1), axis=-1)
    dyaw = ours.poses[..., 2] - navsim[..., 2]
    diffs = [
        ours.poses[..., 0] - navsim[..., 0],
        ours.poses[..., 1] - navsim[..., 1],
        np.arctan2(np.sin(dyaw), np.cos(dyaw)),
        v - navsim[..., 3],
        ours.lon_accel - navsim[..., 5],
        ours.steering - navsim[..., 7],
    ]
    return np.stack([np.abs(d).max(axis=1) for d in diffs], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worker", metavar="DIR", help=argparse.SUPPRESS)
    parser.add_argument("--data", help="dataset folder of Scenarios (every split is used)")
    parser.add_argument("--navsim-root", help="folder holding navsim v1.1's 'navsim' package")
    parser.add_argument("--nuplan-root", help="folder holding nuplan-devkit v1.2's 'nuplan' package")
    parser.add_argument("--navsim-python", help="Python of the venv NAVSIM runs in")
    parser.add_argument("--scenarios", type=int, default=0, help="use only the first N scenarios (0: all)")
    parser.add_argument("--random", type=int, default=1000, help="random scene-free plans")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="markdown file to write")
    args = parser.parse_args()
    if args.worker:
        worker(Path(args.worker))
        return
    for name in ("data", "navsim_root", "nuplan_root", "navsim_python", "out"):
        if getattr(args, name) is None:
            parser.error(f"--{name.replace('_', '-')} is required")

    import scipy
    import shapely

    from adr1.data.store import DatasetStore
    from adr1.planning import PDMConfig, PDMScene, PlannerInput, RuleBasedPlanner, scene_progress, score_trajectories
    from adr1.planning.comfort import COMFORT_CHECKS, comfort_checks
    from adr1.planning.tracking import track_trajectories

    load_before = load_average()
    rng = np.random.default_rng(args.seed)
    store = DatasetStore.open(args.data)
    entries = [e for e in store.entries() if e["kind"] == "scenario"]
    entries = entries[: args.scenarios] if args.scenarios else entries
    config = PDMConfig()
    reference_planner = RuleBasedPlanner(scorer=config)
    ours: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="navsim_equivalence_") as tmp:
        folder = Path(tmp)
        family, plans, v0, a0 = sweep_plans(rng, args.random)
        np.savez(folder / "sweep.npz", plans=plans, v0=v0, a0=a0)
        sweep_states = track_trajectories(plans, v0, a0)
        seconds = 0.0
        for n, entry in enumerate(entries):
            scenario = store.load(entry["id"])
            scene = PDMScene.from_scenario(scenario)
            inp = PlannerInput.from_scenario(scenario)
            named = scenario_plans(np.asarray(scenario.expert_trajectory, dtype=np.float64), scene.ego_speed, rng)
            named["rule-based"] = reference_planner.plan(inp)
            batch = np.stack(list(named.values()))
            start = time.perf_counter()
            ref_plan = named["rule-based"]
            ref = scene_progress(scene, ref_plan, config)
            result = score_trajectories(scenario, batch, ref, config, scene)
            seconds += time.perf_counter() - start
            ours[f"scene_{n:04d}"] = {
                "names": list(named),
                "result": result,
                "batch": batch,
                "v0": scene.ego_speed,
                "a0": scene.ego_accel,
                "id": entry["id"],
            }
            export_scene(scene, scenario, batch, ref_plan, folder / f"scene_{n:04d}.npz")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([args.navsim_root, args.nuplan_root]), OMP_NUM_THREADS="1")
        start = time.perf_counter()
        subprocess.run([args.navsim_python, str(Path(__file__).resolve()), "--worker", str(folder)], check=True, env=env)
        navsim_seconds = time.perf_counter() - start
        nav_sweep = dict(np.load(folder / "sweep.navsim.npz"))
        nav_scenes = {k: dict(np.load(folder / f"{k}.navsim.npz")) for k in ours}
    navsim_version = subprocess.run(
        [args.navsim_python, "-c", "import numpy, scipy, shapely; print(numpy.__version__, scipy.__version__, shapely.__version__)"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()

    # tracker and comfort over every plan
    sweep_err = _state_errors(sweep_states, nav_sweep["states"])
    sweep_comfort = comfort_checks(sweep_states)
    scene_err, scene_comfort, nav_comfort, scene_family = [], [], [], []
    rows: list[dict] = []
    for key, o in ours.items():
        states = track_trajectories(o["batch"], o["v0"], o["a0"])
        nav = nav_scenes[key]
        scene_err.append(_state_errors(states, nav["states"]))
        scene_comfort.append(comfort_checks(states))
        nav_comfort.append(nav["comfort_checks"])
        for i, name in enumerate(o["names"]):
            family_name = name.split(" ")[0] if name.startswith(("noisy", "sideways", "retimed")) else name
            scene_family.append(family_name)
            rows.append(
                {
                    "scenario": o["id"],
                    "plan": name,
                    "family": family_name,
                    **{k: (float(getattr(o["result"], k)[i]), float(nav[k][i])) for k in ("nc", "dac", "ttc", "comfort", "ep", "pdms")},
                }
            )
    scene_err, scene_comfort, nav_comfort = np.concatenate(scene_err), np.concatenate(scene_comfort), np.concatenate(nav_comfort)
    all_err = np.concatenate([sweep_err, scene_err])
    all_ours_c = np.concatenate([sweep_comfort, scene_comfort])
    all_nav_c = np.concatenate([nav_sweep["comfort"], nav_comfort])[:, [NAVSIM_COMFORT_ORDER.index(c) for c in COMFORT_CHECKS]]
    families = family + scene_family
    n_logs = len({e.get("log", e["id"]) for e in store.entries()})
    used_logs = len({e.get("log", e["id"]) for e in entries})

    lines = [
        "# adr1's PDM pipeline against NAVSIM v1.1's own code",
        "",
        "Produced by `benchmarks/navsim_equivalence.py` (command below): the same plans and initial ego states go "
        "through adr1 (`track_trajectories`, `comfort_checks`, `score_trajectories`) and through NAVSIM v1.1 + "
        "nuplan-devkit v1.2 run unmodified from their sources in a separate venv (`PDMSimulator`, "
        "`ego_is_comfortable`, `PDMScorer` on [reference, plan], as `navsim.evaluate.pdm_score` scores). "
        "NAVSIM's scene is built from the same `PDMScene`: every object's footprint at every 10 Hz step "
        "(vehicles as `Agent`s with their speed at that step — NAVSIM applies its own stopped-when-first-seen rule — "
        "statics as `StaticObject`s), the "
        "drivable area as ROADBLOCK polygons, the lanes as LANE polygons, the route as the centreline; the "
        f"initial ego state at t = {TIME_US} µs (a log-like timestamp) with the clip's speed and acceleration, "
        "wheels straight.",
        "",
        f"{len(all_err)} tracked plans ({len(family)} scene-free, {len(scene_family)} on {len(ours)} scenarios of "
        f"`{args.data}`: {store.config.get('generator', '?')}, preset {store.config.get('preset', '?')}, seed "
        f"{store.config.get('seed', '?')}; {used_logs} of its {n_logs} logs, every split).",
        "",
        "## Tracker: largest difference of any state at any of the 41 steps",
        "",
        "| state | max | 99.9th percentile of per-plan max |",
        "|---|---|---|",
    ]
    units = {"x": "m", "y": "m", "heading": "rad", "speed": "m/s", "accel": "m/s²", "steering": "rad"}
    for i, name in enumerate(STATE_NAMES):
        lines.append(f"| {name} ({units[name]}) | {all_err[:, i].max():.2e} | {np.quantile(all_err[:, i], 0.999):.2e} |")
    lines += [
        "",
        "Largest position difference per plan family:",
        "",
        "| family | plans | max position error (m) | max heading error (rad) |",
        "|---|---|---|---|",
    ]
    for fam in dict.fromkeys(families):
        sel = np.array([f == fam for f in families])
        lines.append(f"| {fam} | {sel.sum()} | {all_err[sel][:, :2].max():.2e} | {all_err[sel][:, 2].max():.2e} |")
    agree = all_ours_c == all_nav_c
    lines += ["", "## Comfort verdicts", "", "| check | plans agreeing | disagreeing |", "|---|---|---|"]
    for i, name in enumerate(COMFORT_CHECKS):
        lines.append(f"| {name} | {agree[:, i].sum()} / {len(agree)} | {(~agree[:, i]).sum()} |")
    overall = all_ours_c.all(axis=1) == all_nav_c.all(axis=1)
    lines.append(f"| all six (C) | {overall.sum()} / {len(overall)} | {(~overall).sum()} |")
    brake = np.array(["to standstill" in f for f in family])
    b4 = np.array([f.startswith("brake -4 ") for f in family])
    lines += [
        "",
        f"Brakes to standstill in the sweep ({brake.sum()} plans): comfortable in NAVSIM "
        f"{100 * nav_sweep['comfort'][brake].all(axis=1).mean():.1f} %, in adr1 {100 * sweep_comfort[brake].all(axis=1).mean():.1f} %; "
        f"at −4.0 m/s² ({b4.sum()} plans, 1..20 m/s, start accel 0 / −2 / −4): NAVSIM "
        f"{100 * nav_sweep['comfort'][b4].all(axis=1).mean():.1f} %, adr1 {100 * sweep_comfort[b4].all(axis=1).mean():.1f} %.",
    ]
    diff = np.array([abs(r["pdms"][0] - r["pdms"][1]) for r in rows])
    lines += [
        "",
        "## PDM score, per plan on the scenarios",
        "",
        f"{len(rows)} plans: |PDMS(adr1) − PDMS(NAVSIM)| ≤ {PDMS_TOLERANCE:g} for "
        f"{(diff <= PDMS_TOLERANCE).sum()} ({100 * (diff <= PDMS_TOLERANCE).mean():.2f} %); largest difference {diff.max():.2e}; "
        f"mean PDMS adr1 {np.mean([r['pdms'][0] for r in rows]):.4f}, NAVSIM {np.mean([r['pdms'][1] for r in rows]):.4f}.",
        "",
        "Per family: plans whose PDMS agrees within 1e-3, whose NC, DAC, TTC and C are equal, whose EP agrees within "
        "1e-3; how often NAVSIM itself found an at-fault collision (NC < 1), left the road (DAC 0), failed TTC or "
        "comfort (so the rules were exercised); the mean PDMS.",
        "",
        "| family | plans | PDMS within 1e-3 | NC | DAC | TTC | C | EP within 1e-3 | NAVSIM NC<1 / DAC 0 / TTC 0 / C 0 "
        "| mean PDMS adr1 / NAVSIM |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for fam in dict.fromkeys(r["family"] for r in rows):
        sel = [r for r in rows if r["family"] == fam]
        same = {k: sum(r[k][0] == r[k][1] for r in sel) for k in ("nc", "dac", "ttc", "comfort")}
        ep = sum(abs(r["ep"][0] - r["ep"][1]) <= PDMS_TOLERANCE for r in sel)
        pd = sum(abs(r["pdms"][0] - r["pdms"][1]) <= PDMS_TOLERANCE for r in sel)
        fired = " / ".join(str(sum(r[k][1] < 1.0 for r in sel)) for k in ("nc", "dac", "ttc", "comfort"))
        lines.append(
            f"| {fam} | {len(sel)} | {pd} | {same['nc']} | {same['dac']} | {same['ttc']} | {same['comfort']} | {ep} | "
            f"{fired} | {np.mean([r['pdms'][0] for r in sel]):.3f} / {np.mean([r['pdms'][1] for r in sel]):.3f} |"
        )
    bad = [r for r in rows if abs(r["pdms"][0] - r["pdms"][1]) > PDMS_TOLERANCE]
    if bad:
        lines += [
            "",
            f"The {len(bad)} plans outside {PDMS_TOLERANCE:g} (adr1 / NAVSIM):",
            "",
            "| scenario | plan | NC | DAC | TTC | C | EP | PDMS |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in bad[:40]:
            cells = " | ".join(f"{r[k][0]:.3f} / {r[k][1]:.3f}" for k in ("nc", "dac", "ttc", "comfort", "ep", "pdms"))
            lines.append(f"| {r['scenario']} | {r['plan']} | {cells} |")
        if len(bad) > 40:
            lines.append(f"| … {len(bad) - 40} more | | | | | | | |")
    lines += [
        "",
        f"adr1 scored the {len(rows)} scenario plans (plus one reference each) in {seconds:.1f} s; NAVSIM's worker "
        f"(simulation of every plan, one `PDMScorer` call per plan) took {navsim_seconds:.1f} s.",
    ]
    setup = [
        *(
            [
                f"adr1 generate --preset {store.config['preset']} --logs {n_logs} --seed {store.config['seed']} "
                f"--stride {store.config.get('stride', 2)} --out {args.data}"
            ]
            if store.config.get("generator") == "adr1.world"
            else []
        ),
        "git -C <navsim mirror> archive v1.1 navsim | tar -x -C /tmp/navsim-src/navsim",
        "git -C <nuplan-devkit mirror> archive nuplan-devkit-v1.2 nuplan | tar -x -C /tmp/navsim-src/nuplan",
        "python -m venv /tmp/navsim-venv && /tmp/navsim-venv/bin/pip install numpy scipy shapely pyquaternion geopandas "
        "aiofiles aioboto3 retry opencv-python-headless pillow matplotlib rasterio requests tqdm pytest hydra-core",
    ]
    machine = machine_line(
        load_before,
        {"SciPy": scipy.__version__, "Shapely": shapely.__version__, "NAVSIM's venv NumPy / SciPy / Shapely": " / ".join(navsim_version)},
    )
    write_report(args.out, report_text(lines[0].removeprefix("# "), lines[2:], machine, "\n".join([*setup, command_line(__file__)])))


if __name__ == "__main__":
    sys.exit(main())
