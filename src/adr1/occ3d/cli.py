"""``adr1 import-occ3d`` and ``adr1 export-occ3d``: the Occ3D-nuScenes data path's command line."""

from __future__ import annotations

import argparse

from adr1.config import add_config_flags, config_from_args, positive_int
from adr1.data.store import DatasetStore
from adr1.io.paths import check_out_outside
from adr1.occ3d.nuscenes_instances import NUSCENES_VERSIONS
from adr1.occ3d.reader import ImportConfig, format_import_summary, import_occ3d
from adr1.occ3d.writer import export_occ3d, format_export_summary


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``import-occ3d`` and ``export-occ3d`` sub-commands."""
    p = sub.add_parser(
        "import-occ3d",
        help="cut Occ3D-nuScenes scenes into scenarios and clips in their anchor frames (a dataset store)",
        description="Read OCC3D_ROOT/annotations.json and gts/<scene>/<token>/labels.npz, cut every scene into "
        "sliding windows (H history + F future keyframes), warp each frame into the window's anchor "
        "frame and store the windows: as scenarios (with drivable area, agent futures and the expert's "
        "4 s, for evaluate, curate, pretrain-policy and refine) where the scene goes on 4 s past the "
        "anchor, else as clips. Reruns resume. See docs/occ3d.md.",
    )
    p.add_argument("--root", required=True, help="Occ3D-nuScenes root (holds annotations.json and gts/)")
    p.add_argument("--out", required=True, help="dataset folder (created, or resumed if it exists)")
    p.add_argument(
        "--nuscenes",
        default=None,
        metavar="NUSCENES_ROOT",
        help="nuScenes root: agents and instances from its annotations (needs the 'nuscenes' extra); default DBSCAN",
    )
    p.add_argument(
        "--nuscenes-version", default=None, choices=NUSCENES_VERSIONS, help="nuScenes table folder (default: the first of these present)"
    )
    p.add_argument("--workers", type=positive_int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p.add_argument_group("import settings (ImportConfig)"), ImportConfig)
    p.set_defaults(run=_run_import)

    e = sub.add_parser(
        "export-occ3d",
        help="write a dataset of ours in the Occ3D-nuScenes layout (for OccWorld, I²-World, ...)",
        description="Write every clip of a dataset store as gts/<scene>/<token>/labels.npz plus annotations.json: "
        "windows of one log become one scene, frames are warped into their own ego frames on the "
        "Occ3D grid. See docs/occ3d.md.",
    )
    e.add_argument("--data", required=True, help="dataset folder (adr1 generate / import-occ3d / synthesize output)")
    e.add_argument("--out", required=True, help="Occ3D root to write (empty, absent, or an earlier export)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(run=_run_export)


def _run_import(args: argparse.Namespace) -> int:
    config = config_from_args(ImportConfig, args)
    check_out_outside(args.out, root=args.root, nuscenes=args.nuscenes)
    summary = import_occ3d(
        args.root,
        args.out,
        config,
        nuscenes_root=args.nuscenes,
        nuscenes_version=args.nuscenes_version,
        workers=args.workers,
        progress=not args.quiet,
    )
    print(format_import_summary(summary, args.out))
    print(f"wrote {args.out}")
    return 0


def _run_export(args: argparse.Namespace) -> int:
    check_out_outside(args.out, data=args.data)  # before the store is opened: a refused --out is named first
    summary = export_occ3d(DatasetStore.open(args.data), args.out, progress=not args.quiet)
    print(format_export_summary(summary, args.out))
    print(f"wrote {args.out}")
    return 0
