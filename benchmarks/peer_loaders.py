"""Run OccWorld's or I²-World's own dataset loader on ``adr1 export-occ3d`` folders: does a peer read our export?

This is a compatibility check, not a timing. It imports the peer's dataset module from a
checkout of its repository (OccWorld: ``dataset/dataset.py``; I²-World:
``mmdet3d/datasets/nuscenes_world_dataset.py`` and the ``nuscenes_get_rt_matrix`` function of
``mmdet3d/datasets/utils.py``), with stand-ins for the heavy packages those modules import but
the loading does not need (mmdet3d's registries and box class, mmcv's ``load``, torch, the
nuScenes devkit's ``transform_matrix``), and walks every item of every split the way the
peer's training does: OccWorld's ``nuScenesSceneDatasetLidar`` (16 frames, as its world-model
config) and ``nuScenesSceneDatasetLidarTraverse`` (12 frames, test mode, as its evaluation
config); I²-World's ``NuScenesWorldDataset.get_data_info`` (6 future frames, 4 previous ones
outside training), opening every ``labels.npz`` the item names. It reports item counts and
shapes, or the first failure.

It does not import adr1 and needs only NumPy and pyquaternion, so that it runs under the peer's
own NumPy (OccWorld pins 1.24.3, I²-World 1.23.5; pickles written under NumPy 2 must load
there). Run it from the repository root, once per peer, in an environment with that NumPy:

    python benchmarks/peer_loaders.py --peer occworld --checkout OCCWORLD --export EXPORT ... --out docs/benchmarks/peer_loaders_occworld.md
    python benchmarks/peer_loaders.py --peer i2world --checkout I2WORLD --export EXPORT ... --out docs/benchmarks/peer_loaders_i2world.md
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import shlex
import shutil
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

_REGISTRY = "class _Registry:\n    def register_module(self):\n        return lambda cls: cls\n"
_BOXES = (
    "import numpy as np\n"
    "class Box3DMode:\n    LIDAR = 0\n"
    "class LiDARInstance3DBoxes:\n"
    "    def __init__(self, tensor, box_dim=7, origin=None):\n"
    "        self.tensor = np.asarray(tensor).reshape(-1, box_dim)\n"
    "    def convert_to(self, mode):\n        return self\n"
)
_STUBS = {
    "occworld": {
        "dataset/__init__.py": _REGISTRY + "OPENOCC_DATASET = _Registry()\n",
        "mmdet3d/__init__.py": "",
        "mmdet3d/structures/__init__.py": "",
        "mmdet3d/structures/bbox_3d.py": _BOXES,
        "torch/__init__.py": "",
    },
    "i2world": {
        "mmcv.py": "import pickle\ndef load(file, file_format=None):\n    return pickle.load(file)\n",
        "cv2.py": "",
        "tqdm.py": "def tqdm(items, *args, **kwargs):\n    return items\n",
        "terminaltables.py": "class AsciiTable:\n    pass\n",
        "torch/__init__.py": "import numpy as np\nFloatTensor = np.asarray\n",
        "nuscenes/__init__.py": "",
        "nuscenes/utils/__init__.py": "",
        "nuscenes/utils/geometry_utils.py": (
            "import numpy as np\n"
            "def transform_matrix(translation, rotation, inverse=False):\n"
            "    m = np.eye(4)\n"
            "    r = rotation.rotation_matrix\n"
            "    m[:3, :3] = r.T if inverse else r\n"
            "    m[:3, 3] = -r.T @ np.asarray(translation) if inverse else np.asarray(translation)\n"
            "    return m\n"
        ),
        "mmdet3d/__init__.py": "",
        "mmdet3d/utils.py": "def get_root_logger():\n    return None\n",
        "mmdet3d/core/__init__.py": "",
        "mmdet3d/core/bbox/__init__.py": "",
        "mmdet3d/core/bbox/structures.py": _BOXES,
        "mmdet3d/datasets/__init__.py": "",
        "mmdet3d/datasets/builder.py": _REGISTRY + "DATASETS = _Registry()\n",
        "mmdet3d/datasets/occ_metrics.py": "class Metric_mIoU:\n    pass\n",
        "mmdet3d/datasets/custom_3d.py": (
            "class Custom3DDataset:\n"
            "    def __init__(self, data_root, ann_file, pipeline=None, classes=None, test_mode=False, filter_empty_gt=True,\n"
            "                 generate_mode=False, generate_scene=None, **kwargs):\n"
            "        self.data_root, self.ann_file, self.test_mode = data_root, ann_file, test_mode\n"
            "        self.generate_mode, self.generate_scene = generate_mode, generate_scene\n"
            "        with open(ann_file, 'rb') as f:\n"
            "            self.data_infos = self.load_annotations(f)\n"
            "    def __len__(self):\n"
            "        return len(self.data_infos)\n"
        ),
    },
}
SPLITS = ("train", "val", "test")


def _lay_out(peer: str, checkout: Path, folder: Path) -> None:
    """Write the stand-ins into ``folder`` and copy the peer's own modules beside them."""
    for rel, text in _STUBS[peer].items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)
    if peer == "occworld":
        shutil.copy(checkout / "dataset/dataset.py", folder / "dataset/dataset.py")
        return
    shutil.copy(checkout / "mmdet3d/datasets/nuscenes_world_dataset.py", folder / "mmdet3d/datasets/nuscenes_world_dataset.py")
    source = (checkout / "mmdet3d/datasets/utils.py").read_text()
    start = source.index("def nuscenes_get_rt_matrix(")
    end = source.find("\ndef ", start + 1)
    function = source[start : end if end >= 0 else len(source)]
    (folder / "mmdet3d/datasets/utils.py").write_text("import numpy as np\nfrom pyquaternion import Quaternion\n\n" + function + "\n")


def _check_occworld(export: Path) -> list[str]:
    from dataset.dataset import nuScenesSceneDatasetLidar, nuScenesSceneDatasetLidarTraverse  # type: ignore[import-not-found]

    lines = []
    for split in SPLITS:
        infos = export / f"nuscenes_infos_{split}_temporal_v3_scene.pkl"
        if not infos.is_file():
            continue
        metas: dict[str, Any] = {}
        train = nuScenesSceneDatasetLidar(f"{export}/", return_len=16, offset=0, imageset=str(infos), times=1)
        for i in range(len(train)):
            occs, _, metas = train[i]
            assert occs.shape == (16, 200, 200, 16) and occs.dtype == np.int64 and int(occs.max()) <= 17, occs.shape
            assert metas["rel_poses"].shape == (16, 2) and metas["gt_mode"].shape == (16, 3)
        walk = nuScenesSceneDatasetLidarTraverse(f"{export}/", return_len=12, offset=0, imageset=str(infos), test_mode=True)
        for i in range(len(walk)):
            occs, _, metas = walk[i]
            assert occs.shape == (12, 200, 200, 16) and metas["gt_bboxes_3d"].tensor.shape == (0, 9)
        last = (
            f"{[round(float(v), 3) for v in metas['rel_poses'][0]]} | {metas['gt_mode'][0].tolist()}"
            if len(train)
            else "no scene of 16 samples | –"
        )
        lines.append(f"| {export.name} | {split} | {len(train.scene_names)} | {len(train)} | {len(walk)} | {last} |")
    return [
        "| export | split | scenes | items, 16 frames | items, 12 frames (traverse) | last rel_poses[0] (m) | its gt_mode[0] |",
        "|---|---|---|---|---|---|---|",
        *lines,
    ]


def _check_i2world(export: Path) -> list[str]:
    from mmdet3d.datasets.nuscenes_world_dataset import NuScenesWorldDataset  # type: ignore[import-not-found]

    if not hasattr(np, "bool"):  # the loader's valid-frame mask uses the alias NumPy removed in 1.24
        np.bool = bool  # type: ignore[misc,assignment]
    lines = []
    with tempfile.TemporaryDirectory() as project:
        os.makedirs(f"{project}/data")
        os.symlink(export.resolve(), f"{project}/data/nuscenes")  # I²-World runs from its checkout, the data at data/nuscenes
        cwd = os.getcwd()
        os.chdir(project)
        try:
            for split in SPLITS:
                infos = f"data/nuscenes/world-nuscenes_infos_{split}.pkl"
                if not os.path.isfile(infos):
                    continue
                training = split == "train"
                dataset = NuScenesWorldDataset(
                    ann_file=infos,
                    data_root="data/nuscenes/",
                    load_future_frame_number=6,
                    load_previous_frame_number=0 if training else 4,
                    load_previous_data=True,
                    use_sequence_group_flag=True,
                    sequences_split_num=2 if training else 1,
                    test_mode=not training,
                )
                full = 0
                for i in range(len(dataset)):
                    item = dataset.get_data_info(i)
                    for path in [item["occ_path"], *item["previous_occ_path"], *item["future_occ_path"]]:
                        assert os.path.isfile(os.path.join(path, "labels.npz")), path
                    assert item["gt_ego_fut_trajs"].shape == (6, 2) and item["gt_ego_fut_cmd"].shape == (6, 3)
                    assert item["curr_to_future_ego_rt"].shape == (6, 4, 4) and item["gt_bboxes_3d"].tensor.shape == (0, 9)
                    full += int(item["valid_frame"].all())
                lines.append(f"| {export.name} | {split} | {len(dataset)} | {len(np.bincount(dataset.flag))} | {full} |")
        finally:
            os.chdir(cwd)
    return ["| export | split | samples | sequence groups | samples with 6 valid future frames |", "|---|---|---|---|---|", *lines]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer", choices=("occworld", "i2world"), required=True)
    parser.add_argument("--checkout", type=Path, required=True, help="a checkout of the peer's repository")
    parser.add_argument("--export", type=Path, nargs="+", required=True, help="folders written by adr1 export-occ3d")
    parser.add_argument("--out", type=Path, help="write the report here (markdown) as well as to stdout")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", DeprecationWarning)
    with tempfile.TemporaryDirectory() as folder:
        _lay_out(args.peer, args.checkout, Path(folder))
        sys.path.insert(0, folder)
        importlib.invalidate_caches()
        check = _check_occworld if args.peer == "occworld" else _check_i2world
        rows: list[str] = []
        for export in args.export:
            table = check(export)
            rows = [*(rows or table[:2]), *table[2:]]
    name = {"occworld": "OccWorld", "i2world": "I²-World"}[args.peer]
    report = "\n".join(
        [
            f"# {name}'s own loader on adr1 exports",
            "",
            f"Command: `python {' '.join(shlex.quote(a) for a in [Path(sys.argv[0]).as_posix(), *(argv or sys.argv[1:])])}`",
            f"Python {platform.python_version()}, NumPy {np.__version__}.",
            "Every item of every split loaded; every labels file it names opened.",
            "",
            *rows,
            "",
        ]
    )
    print(report)
    if args.out:
        args.out.write_text(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
