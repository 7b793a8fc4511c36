"""Training curves: metrics logged per step (``metrics.jsonl`` records) as one PNG of panels."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from adr1.io.atomic import atomic_write_bytes

DPI = 100


def plot_training_curves(
    records: Sequence[Mapping[str, Any]],
    panels: Mapping[str, Sequence[str]],
    path: Path | str,
    log_scale: Sequence[str] = (),
    suptitle: str | None = None,
) -> Path:
    """One panel per ``panels`` item (title → metric keys), each key's value against ``step``; returns ``path``.

    Panels named in ``log_scale`` use a logarithmic y axis (values are floored at 1e-6).
    Keys missing from a record are skipped for that record.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), squeeze=False)
    for ax, (title, keys) in zip(axes[0], panels.items()):
        for key in keys:
            points = [(r["step"], r[key]) for r in records if r.get(key) is not None]
            if points:
                steps, values = zip(*points)
                ax.plot(steps, [max(v, 1e-6) for v in values] if title in log_scale else values, label=key)
        if title in log_scale:
            ax.set_yscale("log")
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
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
