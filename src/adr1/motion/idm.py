"""The Intelligent Driver Model (Treiber, Hennecke and Helbing 2000): a follower's acceleration behind its leaders.

Speeds in m/s, gaps bumper to bumper in metres along the follower's path, accelerations in
m/s². Vectorised over followers and their candidate leaders.
"""

from __future__ import annotations

import numpy as np


def idm_acceleration(
    v: np.ndarray,
    v_desired: np.ndarray,
    gap: np.ndarray,
    v_lead: np.ndarray,
    accel_max: float,
    decel: float,
    headway: float,
    min_gap: float,
) -> np.ndarray:
    """Intelligent Driver Model acceleration float[C] (m/s²) of C followers against M candidate leaders each.

    ``v``, ``v_desired`` float[C] (m/s); ``gap`` float[C, M] bumper-to-bumper (m, ``inf``
    where there is no leader); ``v_lead`` float[C, M] the leaders' speeds along the path.
    The most constraining leader wins.
    """
    free_term = (v / np.maximum(v_desired, 0.1)) ** 4
    follower = v[:, None]
    s_star = min_gap + np.maximum(0.0, follower * headway + follower * (follower - v_lead) / (2.0 * np.sqrt(accel_max * decel)))
    interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.1)) ** 2, 0.0)
    worst = interaction.max(axis=1) if gap.shape[1] else np.zeros_like(v)
    return accel_max * (1.0 - free_term - worst)


def idm_accel(v: float, v_desired: float, gap: np.ndarray, v_lead: np.ndarray, a_max: float, b: float, headway: float, s0: float) -> float:
    """:func:`idm_acceleration` for one follower and its candidate leaders ``gap``, ``v_lead`` float[M]."""
    return float(
        idm_acceleration(
            np.array([v]),
            np.array([v_desired]),
            np.asarray(gap, dtype=np.float64)[None],
            np.asarray(v_lead, dtype=np.float64)[None],
            a_max,
            b,
            headway,
            s0,
        )[0]
    )
