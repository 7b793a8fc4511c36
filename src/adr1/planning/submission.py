"""Trajectories given in a file, one per scenario id, scored by ``adr1 evaluate --trajectories FILE``.

Like a NAVSIM submission, the file holds one trajectory per scenario token (here the
scenario's clip id): 8 rear-axle poses ``(x, y, yaw)`` at t + 0.5 .. t + 4 s in the scenario's
anchor frame (the ego frame at t: x forward, y left, metres; yaw radians counter-clockwise).
Two layouts:

* ``.json``: ``{"<scenario id>": [[x, y, yaw], ... 8 poses], ...}``;
* ``.npz``: ``ids`` (a string array, N) and ``trajectories`` (float[N, 8, 3]), no pickles.

Every scenario of the evaluated split needs a trajectory; an id that is no scenario of the
dataset is refused (ids of the dataset's other splits are allowed and not scored).
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from adr1.data.clip import PLAN_POSES
from adr1.errors import os_error_text
from adr1.planning.interface import PlannerInput, SequentialPlanner, check_trajectories


class TrajectoryFile(SequentialPlanner):
    """A "planner" that returns the trajectories of a file: ``plan(inp)`` is the file's entry for ``inp.id``."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.name = str(self.path)
        self.trajectories = _read(self.path)

    def check_ids(self, scored: Iterable[str], known: Iterable[str]) -> None:
        """Refuse a file that misses one of the ``scored`` ids or holds one outside ``known`` (the dataset's)."""
        known_set = set(known)
        unknown = sorted(set(self.trajectories) - known_set)
        if unknown:
            raise ValueError(
                f"{self.path}: id {unknown[0]!r} is not a scenario of the dataset"
                + (f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else "")
            )
        missing = [i for i in scored if i not in self.trajectories]
        if missing:
            raise ValueError(
                f"{self.path}: no trajectory for scenario {missing[0]!r}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
            )

    def plan(self, inp: PlannerInput) -> np.ndarray:
        """float[8, 3]: the file's trajectory for scenario ``inp.id``."""
        if inp.id not in self.trajectories:
            raise ValueError(f"{self.path}: no trajectory for scenario {inp.id!r}")
        return self.trajectories[inp.id].copy()


def _read(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such trajectory file")
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"{path}: not a JSON file ({err})") from None
        if not isinstance(data, dict) or not data:
            raise ValueError(f"{path}: must be a non-empty JSON object {{scenario id: [[x, y, yaw] x {PLAN_POSES}]}}")
        items = list(data.items())
    elif path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
            reason = os_error_text(err) if isinstance(err, OSError) else err or type(err).__name__
            raise ValueError(f"{path}: not a readable .npz of plain arrays ({reason})") from None
        if set(arrays) != {"ids", "trajectories"}:
            raise ValueError(f"{path}: an .npz must hold exactly the arrays 'ids' and 'trajectories', got {sorted(arrays)}")
        ids, trajs = arrays["ids"], arrays["trajectories"]
        if ids.dtype.kind != "U" or ids.ndim != 1:
            raise ValueError(f"{path}: field 'ids' must be a 1-D string array, got dtype {ids.dtype} shape {ids.shape}")
        if trajs.ndim != 3 or trajs.shape[0] != ids.shape[0]:
            raise ValueError(
                f"{path}: field 'trajectories' must be float[{ids.shape[0]}, {PLAN_POSES}, 3] (one per id), got shape {trajs.shape}"
            )
        items = list(zip(ids.tolist(), trajs))
    else:
        raise ValueError(f"{path}: a trajectory file must end in .json or .npz")
    out: dict[str, np.ndarray] = {}
    for key, value in items:
        if key in out:
            raise ValueError(f"{path}: id {key!r} appears twice")
        traj = check_trajectories(value, f"{path}: id {key!r}")
        if traj.shape[0] != 1 or np.ndim(value) != 2:
            raise ValueError(f"{path}: id {key!r}: must be float[{PLAN_POSES}, 3] poses (x, y, yaw), got shape {np.shape(value)}")
        out[key] = traj[0]
    return out
