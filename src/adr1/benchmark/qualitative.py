"""Pictures of what world models imagine for an unsafe trajectory, beside the true counterfactual future.

In the manner of the paper's qualitative figure: for one RFB clip per failure type, the true
future at the failure frame (the world as logged, the ego re-stamped along the unsafe
trajectory) and each model's imagination of that frame for the same trajectory; and a GIF of
all future frames side by side. Everything is drawn in the clip's anchor frame.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from adr1.data.clip import Clip
from adr1.data.store import DatasetStore
from adr1.viz import FrameSequence, side_by_side_gif, side_by_side_png
from adr1.world_model.frames import imagine_in_frame
from adr1.world_model.protocol import History, WorldModel

FAILURES = ("offroad", "static", "dynamic")


def imagined_sequence(model: WorldModel, clip: Clip, label: str) -> FrameSequence:
    """``model``'s imagined future frames of ``clip`` under the clip's own future ego trajectory, in the anchor frame."""
    trajectory = clip.ego_poses[clip.history :].astype(np.float64)[None]
    imagined = imagine_in_frame(model, History.from_clip(clip), trajectory, "anchor")
    return FrameSequence(
        semantics=imagined.semantics[0],
        grid=clip.grid,
        ego=imagined.ego[0],
        ego_poses=clip.ego_poses[clip.history :],
        route=clip.route,
        start=clip.history,
        history=clip.history,
        name=label,
    )


def failure_examples(rfb: DatasetStore) -> dict[str, Clip]:
    """The first clip of each failure type in the benchmark store."""
    return {mode: rfb.load_clip(entries[0]["id"]) for mode in FAILURES if (entries := rfb.entries(failure=mode))}


def imagination_figures(
    rfb: DatasetStore, models: Mapping[str, WorldModel], out_dir: str | os.PathLike[str], gif: bool = True
) -> list[Path]:
    """Write ``<mode>.png`` (and ``<mode>.gif``) per failure type into ``out_dir``; returns the files."""
    out, written = Path(out_dir), []
    for mode, clip in failure_examples(rfb).items():
        truth = FrameSequence.from_clip(clip)
        imagined = [imagined_sequence(model, clip, label) for label, model in models.items()]
        assert clip.failure is not None  # failure_examples picks failure clips
        frame = clip.failure.frame
        titles = [f"true future ({mode})", *(f"{label} imagines" for label in models)]
        written.append(side_by_side_png([(truth, frame), *((seq, frame) for seq in imagined)], titles, out / f"{mode}.png"))
        if gif:
            written.append(side_by_side_gif([truth, *imagined], titles, out / f"{mode}.gif"))
    return written
