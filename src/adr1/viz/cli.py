"""``adr1 show``: render a clip, a dataset's clip or an Occ3D frame to a PNG or a GIF.

``adr1 show PATH --out FILE.png|FILE.gif [--frame K] [--id ID] [--compare PATH2]
[--compare-id ID2] [--camera-mask] [--fps N]``

PATH is a clip ``.npz`` written by :func:`adr1.data.clip_io.save_clip`, a dataset folder
(with ``manifest.jsonl``; ``--id`` picks the clip, else the first one), or an Occ3D
``labels.npz`` (keys ``semantics``, ``mask_lidar``, ``mask_camera``; drawn on the Occ3D
grid in its ego frame, with the ego footprint at the origin; ``--camera-mask`` greys out
the voxels the cameras do not see). A ``.png`` shows one frame (default: the current frame,
``history - 1``), a ``.gif`` every frame. ``--compare PATH2`` puts a second source beside
the first.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from adr1.config import RawHelpFormatter, non_negative_int, positive_float
from adr1.data.clip_io import load_clip
from adr1.data.store import DatasetStore
from adr1.errors import os_error_text
from adr1.io.npz import ClipFileError, NpzReader
from adr1.io.paths import check_out_outside
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occupancy.grid import OCC3D
from adr1.viz.clip_views import FrameSequence, side_by_side_gif, side_by_side_png

OUT_SUFFIXES = (".png", ".gif")
OCC3D_KEYS = frozenset({"semantics", "mask_lidar", "mask_camera"})


def register(subparsers: Any) -> None:
    """Add the ``show`` sub-command."""
    p = subparsers.add_parser(
        "show",
        help="render a clip, a dataset clip or an Occ3D frame to PNG / GIF",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=RawHelpFormatter,
    )
    p.add_argument("path", type=Path, help="clip .npz, dataset folder, or Occ3D labels.npz")
    p.add_argument("--out", type=Path, required=True, help="output file: .png (one frame) or .gif (all frames)")
    p.add_argument(
        "--frame", type=non_negative_int, default=None, metavar="K", help="frame index for a .png (default: the current frame, history - 1)"
    )
    p.add_argument("--id", default=None, help="clip id inside a dataset folder (default: the first clip)")
    p.add_argument("--compare", type=Path, default=None, help="a second source to show side by side")
    p.add_argument("--compare-id", default=None, help="clip id inside the --compare dataset folder")
    p.add_argument("--camera-mask", action="store_true", help="Occ3D frames: grey out voxels the cameras do not see")
    p.add_argument("--fps", type=positive_float, default=2.0, metavar="X", help="GIF frames per second")
    p.set_defaults(run=run_show)


def _load_dataset_item(root: Path, clip_id: str | None) -> tuple[Any, str]:
    """The clip (or scenario) ``clip_id`` of the dataset at ``root`` (default: its first item)."""
    store = DatasetStore.open(root)
    ids = [str(e["id"]) for e in store.entries()]
    if not ids:
        raise ValueError(f"dataset {root} holds no clips")
    if clip_id is None:
        clip_id = ids[0]
    elif clip_id not in ids:
        shown = ", ".join(ids[:5]) + (", ..." if len(ids) > 5 else "")
        raise ValueError(f"dataset {root} has no clip {clip_id!r} (it holds {len(ids)}: {shown})")
    return store.load(clip_id), clip_id


def _occ3d_sequence(path: Path, camera_mask: bool) -> FrameSequence:
    semantics, _mask_lidar, mask_camera = load_occ3d_labels(path)
    semantics = np.asarray(semantics, dtype=np.uint8)
    valid = np.asarray(mask_camera).astype(bool) if camera_mask else None
    name = f"Occ3D {path.parent.name}" + (" (camera-visible)" if camera_mask else "")
    # A single frame in its own ego frame: it is "the current frame" (history 1).
    return FrameSequence(
        semantics=semantics,
        grid=OCC3D,
        valid=valid,
        ego_poses=np.zeros((1, 3)),
        history=1,
        name=name,
        ego_track=False,
    )


def load_source(path: Path, clip_id: str | None = None, camera_mask: bool = False) -> FrameSequence:
    """What ``adr1 show`` renders from PATH: a clip file, a dataset folder or an Occ3D frame."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if path.is_dir():
        item, name = _load_dataset_item(path, clip_id)
        seq = FrameSequence.from_clip(getattr(item, "clip", item))
        expert = getattr(item, "expert_trajectory", None)
        if expert is not None and len(expert):
            seq.trajectories.append((np.asarray(expert, dtype=np.float64), (0.55, 0.1, 0.6), "expert"))
        seq.name = f"{path.name}/{name}"
        return seq
    try:
        with NpzReader(path) as reader:
            is_occ3d = set(reader.keys) >= OCC3D_KEYS and len(reader.declared("semantics")[1]) == 3
    except ClipFileError as err:
        raise ValueError(f"cannot read {path} as an .npz file: {err}") from None
    if is_occ3d:
        return _occ3d_sequence(path, camera_mask)
    try:
        clip = load_clip(path)
    except (KeyError, ValueError, OSError) as err:
        reason = os_error_text(err) if isinstance(err, OSError) else str(err)
        raise ValueError(f"cannot read {path} as a clip or an Occ3D frame: {reason}") from None
    return FrameSequence.from_clip(getattr(clip, "clip", clip))


def run_show(args: argparse.Namespace) -> int:
    """Render PATH (and ``--compare``) to ``--out``; prints where the file went."""
    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in OUT_SUFFIXES:
        raise ValueError(f"--out {out}: unknown suffix {out.suffix!r}; use .png (one frame) or .gif (all frames)")
    check_out_outside(out, PATH=args.path, compare=args.compare)
    sources = [load_source(args.path, args.id, args.camera_mask)]
    if args.compare is not None:
        sources.append(load_source(args.compare, args.compare_id, args.camera_mask))
    titles = [s.name for s in sources]
    if suffix == ".png":
        frames = []
        for s in sources:
            k = args.frame if args.frame is not None else s.history - 1
            if not s.start <= k < s.stop:
                raise ValueError(f"--frame {k} is outside {s.name}'s frames {s.start}..{s.stop - 1}")
            frames.append((s, k))
        written = side_by_side_png(frames, titles, out)
    else:
        if args.frame is not None:
            print("adr1 show: --frame is ignored for a .gif (it shows every frame)")
        written = side_by_side_gif(sources, titles, out, fps=args.fps)
    print(f"wrote {written}")
    return 0
