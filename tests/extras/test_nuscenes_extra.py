"""import-occ3d with ``--nuscenes``: agents and instances from nuScenes annotations through nuscenes-devkit.

Runs only where nuscenes-devkit (the ``nuscenes`` extra; it pins numpy < 2) is importable. The
nuScenes root is a hand-made minimal ``v1.0-mini`` folder: the thirteen tables ``NuScenes()``
loads (most of them empty) and the map mask file it checks for. One scene of ten samples: the
ego drives along global +x at 4 m/s, a car ahead of it at 2 m/s, a pedestrian without voxels
beside the road, and an ambulance (a category the lidarseg mapping ignores).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("nuscenes")

from adr1.data import DatasetStore
from adr1.occ3d.layout import Occ3DScene, chain_samples, write_annotations, write_labels, yaw_quaternion
from adr1.occ3d.nuscenes_instances import open_nuscenes, sample_boxes
from adr1.occ3d.reader import format_import_summary, import_occ3d
from adr1.occupancy import FREE, OCC3D, rasterise_boxes

N = 10
EGO_X0, EGO_Y, CAR_X0, CAR_Y = 600.0, 1600.0, 620.0, 1603.0
CAR_SIZE_WLH = (1.8, 4.4, 1.6)
T0_US = 1_532_402_927_647_951


def _tokens(prefix: str) -> list[str]:
    return [f"{prefix}{k:02d}" + "0" * 28 for k in range(N)]


def _chain(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for k, record in enumerate(records):
        record["prev"] = records[k - 1]["token"] if k else ""
        record["next"] = records[k + 1]["token"] if k + 1 < N else ""
    return records


def _nuscenes_root(root: Path, samples: list[str]) -> Path:
    tables = root / "v1.0-mini"
    tables.mkdir(parents=True)
    categories = {"car": "vehicle.car", "ped": "human.pedestrian.adult", "amb": "vehicle.emergency.ambulance"}
    anns: list[dict[str, Any]] = []
    instances = []
    for short in categories:
        tokens = _tokens(f"a{short}")
        records = []
        for k in range(N):
            x = {"car": CAR_X0 + 1.0 * k, "ped": EGO_X0 + 2.0 * k + 5.0, "amb": EGO_X0 - 15.0}[short]
            y = {"car": CAR_Y, "ped": EGO_Y - 6.0, "amb": EGO_Y + 8.0}[short]
            records.append(
                {
                    "token": tokens[k],
                    "sample_token": samples[k],
                    "instance_token": f"inst-{short}",
                    "visibility_token": "4",
                    "attribute_tokens": [],
                    "translation": [x, y, 0.2],
                    "size": list(CAR_SIZE_WLH) if short != "ped" else [0.6, 0.6, 1.7],
                    "rotation": [1.0, 0.0, 0.0, 0.0],
                    "num_lidar_pts": 20,
                    "num_radar_pts": 0,
                }
            )
        anns.extend(_chain(records))
        instances.append(
            {
                "token": f"inst-{short}",
                "category_token": f"cat-{short}",
                "nbr_annotations": N,
                "first_annotation_token": tokens[0],
                "last_annotation_token": tokens[-1],
            }
        )
    sample_records = _chain([{"token": t, "timestamp": T0_US + 500_000 * k, "scene_token": "scene-tok"} for k, t in enumerate(samples)])
    content = {
        "category": [{"token": f"cat-{s}", "name": n, "description": ""} for s, n in categories.items()],
        "attribute": [],
        "visibility": [],
        "sensor": [],
        "calibrated_sensor": [],
        "ego_pose": [],
        "sample_data": [],
        "instance": instances,
        "log": [
            {"token": "log-1", "logfile": "n008-2018-08-01", "vehicle": "n008", "date_captured": "2018-08-01", "location": "boston-seaport"}
        ],
        "scene": [
            {
                "token": "scene-tok",
                "log_token": "log-1",
                "nbr_samples": N,
                "first_sample_token": samples[0],
                "last_sample_token": samples[-1],
                "name": "scene-0061",
                "description": "hand-made",
            }
        ],
        "sample": sample_records,
        "sample_annotation": anns,
        "map": [{"token": "map-1", "log_tokens": ["log-1"], "category": "semantic_prior", "filename": "maps/prior.png"}],
    }
    for name, records in content.items():
        (tables / f"{name}.json").write_text(json.dumps(records))
    (root / "maps").mkdir()
    from PIL import Image

    Image.new("L", (8, 8)).save(root / "maps" / "prior.png")
    return root


def _occ3d_root(root: Path, samples: list[str]) -> Path:
    """Occ3D labels of the scene: road and the car in each sample's ego frame (the pedestrian and ambulance left out)."""
    poses = []
    for k, token in enumerate(samples):
        ego_x = EGO_X0 + 2.0 * k
        semantics = np.full(OCC3D.shape, FREE, np.uint8)
        semantics[:, :, 0] = 11
        length_wl = (CAR_SIZE_WLH[1], CAR_SIZE_WLH[0], CAR_SIZE_WLH[2])
        rasterise_boxes(semantics, OCC3D, [(CAR_X0 + 1.0 * k - ego_x, CAR_Y - EGO_Y, 0.2)], [length_wl], [0.0], 4)
        observed = np.ones(OCC3D.shape, bool)
        write_labels(root / "gts" / "scene-0061" / token / "labels.npz", semantics, observed, observed)
        poses.append(((ego_x, EGO_Y, 0.0), yaw_quaternion(0.0)))
    stamps = [T0_US + 500_000 * k for k in range(N)]
    write_annotations(root, [Occ3DScene("scene-0061", "train", chain_samples("scene-0061", samples, stamps, poses))])
    return root


def test_agents_and_instances_from_nuscenes(tmp_path: Path) -> None:
    samples = _tokens("s")
    nusc_root = _nuscenes_root(tmp_path / "nuscenes", samples)
    occ3d = _occ3d_root(tmp_path / "occ3d", samples)
    nusc = open_nuscenes(nusc_root)
    boxes = sample_boxes(nusc, samples[4], "test")
    assert boxes.instance == ("inst-car", "inst-ped")  # the ambulance maps to 'others', not an agent class
    np.testing.assert_allclose(boxes.size[0], [4.4, 1.8, 1.6])  # length, width, height
    np.testing.assert_allclose(boxes.velocity[0], [2.0, 0.0, 0.0])
    np.testing.assert_allclose(sample_boxes(nusc, samples[0], "test").velocity, 0.0)  # no previous annotation

    summary = import_occ3d(occ3d, tmp_path / "store", nuscenes_root=nusc_root, workers=1, progress=False)
    assert "instances from: nuscenes" in format_import_summary(summary, tmp_path / "store")
    store = DatasetStore.open(tmp_path / "store")
    entry = store.entries()[0]
    assert entry["instances_from"] == "nuscenes"
    clip = store.load_clip(entry["id"])
    car = clip.agents.select(clip.agents.cls == 4)
    ped = clip.agents.select(clip.agents.cls == 7)
    assert len(car) == len(ped) == N and set(car.id.tolist()) == {1} and set(ped.id.tolist()) == {2}
    # Anchor = sample 3, ego at global x = 606: the car at 620 + k is 14 + k ahead (its ego moves 2 m a frame).
    np.testing.assert_allclose(car.center, [[14.0 + k, 3.0, 0.2] for k in range(N)], atol=1e-4)
    # Backward differences to the previous annotation: none before the scene's first sample.
    np.testing.assert_allclose(car.velocity, [[0.0, 0.0]] + [[2.0, 0.0]] * (N - 1), atol=1e-6)
    np.testing.assert_allclose(car.size, [[4.4, 1.8, 1.6]] * N, atol=1e-6)
    np.testing.assert_allclose(clip.ego_speed, 4.0, atol=1e-5)
    assert ((clip.instances == 1) == (clip.semantics == 4)).all() and not (clip.instances == 2).any()


def test_unknown_sample_token_is_named(tmp_path: Path) -> None:
    samples = _tokens("s")
    nusc = open_nuscenes(_nuscenes_root(tmp_path / "nuscenes", samples), "v1.0-mini")
    with pytest.raises(ValueError, match=r"scene-x: sample 'nope' is not in nuScenes v1.0-mini"):
        sample_boxes(nusc, "nope", "scene-x")
    with pytest.raises(FileNotFoundError, match=r"v1\.0-trainval"):
        open_nuscenes(tmp_path / "nuscenes", "v1.0-trainval")
