"""Training curves: metrics logged per step (``metrics.jsonl`` records) as one PNG of panels."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from adr1.io.atomic import atomic_write_bytes

DPI = 100
MARKER_POINTS = 30
"""Series of at most this many points are drawn with a marker at each point (a line of one point is invisible)."""
LOG_DECADES = 3.0
"""A log-scale panel spans at most this many decades below its largest value; smaller values sit on its bottom edge."""


def log_axis(values: Sequence[float]) -> tuple[float, float]:
    """``(floor, bottom)`` of a log-scale panel of ``values``: values below ``floor`` (:data:`LOG_DECADES` decades under the
    largest; 1e-6 without a positive value) are drawn at it, and the axis starts at ``bottom``, the smallest value drawn."""
    top = max(values, default=0.0)
    floor = top * 10.0**-LOG_DECADES if top > 0 else 1e-6
    return floor, max(floor, min(values, default=floor))


def plot_training_curves(
    records: Sequence[Mapping[str, Any]],
    panels: Mapping[str, Sequence[str]],
    path: Path | str,
    log_scale: Sequence[str] = (),
    suptitle: str | None = None,
) -> Path:
    """One panel per ``panels`` item (title → metric keys), each key's value against ``step``; returns ``path``.

    Panels named in ``log_scale`` use a logarithmic y axis down to the smallest value, but at most :data:`LOG_DECADES`
    decades below the largest; smaller values (zeros included) are drawn on the bottom edge, and the panel says so. Series of at most
    :data:`MARKER_POINTS` points have markers. Keys missing from a record are skipped for that record.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), squeeze=False)
    for ax, (title, keys) in zip(axes[0], panels.items()):
        series = {key: [(r["step"], float(r[key])) for r in records if r.get(key) is not None] for key in keys}
        series = {key: points for key, points in series.items() if points}
        floor, low = log_axis([v for points in series.values() for _, v in points]) if title in log_scale else (None, None)
        clipped = False
        for key, points in series.items():
            steps, values = zip(*points)
            if floor is not None:
                clipped |= min(values) < floor
                values = tuple(max(v, floor) for v in values)
            ax.plot(steps, values, label=key, marker="o" if len(points) <= MARKER_POINTS else None, markersize=4)
        if floor is not None:
            ax.set_yscale("log")
            if series and low is not None:
                ax.set_ylim(bottom=low * 0.8)
            if clipped:
                ax.text(0.01, 0.01, f"values below {floor:.1e} drawn at the bottom", transform=ax.transAxes, fontsize=7, color="grey")
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        if series:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "not logged", ha="center", va="center", transform=ax.transAxes, color="grey")
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, facecolor="white")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)
