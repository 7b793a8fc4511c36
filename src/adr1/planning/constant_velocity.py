"""The constant-velocity baseline: keep the current speed and heading for 4 s."""

from __future__ import annotations

import numpy as np

from adr1.planning.interface import PLAN_TIMES, PlannerInput, SequentialPlanner


class ConstantVelocityPlanner(SequentialPlanner):
    """Straight ahead along +x (the current heading in the anchor frame) at the current speed."""

    name = "constant-velocity"

    def plan(self, inp: PlannerInput) -> np.ndarray:
        """float[8, 3]: poses ``(v·t, 0, 0)`` at t = 0.5 .. 4 s."""
        traj = np.zeros((PLAN_TIMES.size, 3))
        traj[:, 0] = max(float(inp.ego_speed), 0.0) * PLAN_TIMES
        return traj
