"""The comfort (C) sub-score: six bounds on the ego's tracked 10 Hz motion, as in NAVSIM v1.

The signals are those of :class:`~adr1.planning.trajectory.EgoStates` from the tracker
(:mod:`adr1.planning.tracking`): longitudinal acceleration is the bicycle model's lagged
acceleration (state 0: the ego's acceleration at t), lateral acceleration is 0 (a kinematic
bicycle has none; NAVSIM's state 0 carries the logged one, our clips hold none), yaw is the
tracked heading. Derivatives are Savitzky–Golay estimates (``scipy.signal.savgol_filter``, default
``interp`` edge mode; the filter is linear, so it is applied as its matrix, computed once
by filtering the identity) over the 41 states, with NAVSIM's windows and orders:

=====================  =============================================  ====================
check                  signal                                         bound
=====================  =============================================  ====================
longitudinal accel     lon. accel smoothed, window 41, order 2         in (-4.05, 2.40) m/s²
lateral accel          lat. accel smoothed, window 41, order 2         abs < 4.89 m/s²
jerk                   d/dt of |accel| (|accel| smoothed window 8,     abs < 8.37 m/s³
                       order 2; derivative window 41, order 2)
longitudinal jerk      d/dt of lon. accel (smoothed window 8,          abs < 4.13 m/s³
                       order 2; derivative window 41, order 2)
yaw rate               d/dt of unwrapped yaw, window 5, order 2        abs < 0.95 rad/s
yaw acceleration       d²/dt² of unwrapped yaw, window 5, order 3      abs < 1.93 rad/s²
=====================  =============================================  ====================

A window of 41 over 41 states is a single least-squares polynomial over the whole 4 s, so
the acceleration checks see the trend of the manoeuvre, not a momentary spike; the yaw
windows of 5 (0.5 s) are NAVSIM's too (its yaw helpers do not forward the window they are
given). Every filtered signal is rounded to 8 decimals where NAVSIM rounds it (each
smoothed acceleration, the jerks, the yaw rate and acceleration), so a value on a bound is
judged as there. A trajectory is comfortable when every check holds at every state.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from adr1.data.clip import SIM_DT
from adr1.planning.trajectory import EgoStates

MIN_LON_ACCEL = -4.05
MAX_LON_ACCEL = 2.40
MAX_ABS_LAT_ACCEL = 4.89
MAX_ABS_JERK = 8.37
MAX_ABS_LON_JERK = 4.13
MAX_ABS_YAW_RATE = 0.95
MAX_ABS_YAW_ACCEL = 1.93

COMFORT_CHECKS: tuple[str, ...] = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_rate", "yaw_accel")
"""Names of the columns of :func:`comfort_checks`."""

_ACCEL_SMOOTH_WINDOW = 8
_YAW_WINDOW = 5
_DECIMALS = 8


@lru_cache(maxsize=32)
def _savgol_operator(n: int, window: int, order: int, deriv: int) -> np.ndarray:
    """float[n, n] ``A`` with ``savgol_filter(x, ...) == A @ x`` for signals of length ``n`` (the filter is linear)."""
    op = savgol_filter(np.eye(n), window_length=min(window, n), polyorder=order, deriv=deriv, delta=SIM_DT, axis=0)
    op.setflags(write=False)
    return op


def _smooth(signal: np.ndarray, window: int, order: int, deriv: int = 0) -> np.ndarray:
    """``scipy.signal.savgol_filter`` along the last axis (``interp`` edges), applied as its matrix, rounded as NAVSIM rounds."""
    return np.round(signal @ _savgol_operator(signal.shape[-1], window, order, deriv).T, _DECIMALS)


def comfort_signals(states: EgoStates) -> dict[str, np.ndarray]:
    """The six filtered signals float[B, 41], keyed as :data:`COMFORT_CHECKS`."""
    n = states.poses.shape[1]
    magnitude = np.hypot(states.lon_accel, states.lat_accel)
    yaw = states.poses[..., 2]
    return {
        "lon_accel": _smooth(states.lon_accel, n, 2),
        "lat_accel": _smooth(states.lat_accel, n, 2),
        "jerk": _smooth(_smooth(magnitude, _ACCEL_SMOOTH_WINDOW, 2), n, 2, deriv=1),
        "lon_jerk": _smooth(_smooth(states.lon_accel, _ACCEL_SMOOTH_WINDOW, 2), n, 2, deriv=1),
        "yaw_rate": _smooth(yaw, _YAW_WINDOW, 2, deriv=1),
        "yaw_accel": _smooth(yaw, _YAW_WINDOW, 3, deriv=2),
    }


def comfort_checks(states: EgoStates) -> np.ndarray:
    """bool[B, 6]: whether each check of :data:`COMFORT_CHECKS` holds over the whole horizon."""
    sig = comfort_signals(states)
    bounds = {
        "lon_accel": (MIN_LON_ACCEL, MAX_LON_ACCEL),
        "lat_accel": (-MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL),
        "jerk": (-MAX_ABS_JERK, MAX_ABS_JERK),
        "lon_jerk": (-MAX_ABS_LON_JERK, MAX_ABS_LON_JERK),
        "yaw_rate": (-MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE),
        "yaw_accel": (-MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL),
    }
    return np.stack([((sig[k] > lo) & (sig[k] < hi)).all(axis=-1) for k, (lo, hi) in bounds.items()], axis=-1)
