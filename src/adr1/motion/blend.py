"""Smooth blends over normalised time ``u`` in [0, 1]: the quintic smoothstep (lane changes, lateral offsets)."""

from __future__ import annotations

import numpy as np


def smoothstep(u: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Quintic smoothstep value and derivative, ``u`` clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2), 30 * u**2 * (1 - u) ** 2
