"""Tests of adr1.viz: BEV colours and orientation, PNG / GIF output, the ``adr1 show`` CLI."""

from __future__ import annotations

import importlib
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from adr1.data.clip import AgentTable, Clip, Failure
from adr1.data.clip_io import save_clip
from adr1.data.store import DatasetStore
from adr1.occupancy.boxes import rasterise_boxes
from adr1.occupancy.classes import CLASS_ID, FREE, PALETTE
from adr1.occupancy.ego import stamp_ego
from adr1.occupancy.grid import OCC3D, TINY, GridSpec
from adr1.viz import (
    EGO_COLOR,
    EGO_HIT_COLOR,
    FREE_COLOR,
    INVALID_COLORS,
    FrameSequence,
    bev_image,
    clip_frame_figure,
    clip_gif,
    figure_to_array,
    shaded_color,
    side_by_side_gif,
    side_by_side_png,
)
from adr1.viz.clip_views import DPI, PANEL_INCHES

CAR, ROAD, SIDEWALK, VEG = CLASS_ID["car"], CLASS_ID["driveable_surface"], CLASS_ID["sidewalk"], CLASS_ID["vegetation"]
SMALL = GridSpec(shape=(10, 10, 4), voxel=(1.0, 1.0, 1.0), range_min=(-5.0, -5.0, -1.0), name="small")


def pixel(img: np.ndarray, grid: GridSpec, ix: int, iy: int) -> np.ndarray:
    """The documented orientation: row = X-1-ix (x up), column = Y-1-iy (y left)."""
    return img[grid.shape[0] - 1 - ix, grid.shape[1] - 1 - iy]


def small_world() -> np.ndarray:
    sem = np.full(SMALL.shape, FREE, dtype=np.uint8)
    sem[:, :, 0] = ROAD
    sem[7, 2, 2] = CAR  # a floating car voxel at z index 2, above the road (x front, y right)
    return sem


def test_bev_colours_and_orientation() -> None:
    sem = small_world()
    img = bev_image(sem, SMALL)
    assert img.shape == (10, 10, 3) and img.dtype == np.uint8
    car = pixel(img, SMALL, 7, 2)
    np.testing.assert_array_equal(car, shaded_color(CAR, 2, 4))
    assert not np.array_equal(car, PALETTE[CAR])  # shaded by height ...
    ratio = car.astype(float) / np.maximum(PALETTE[CAR], 1)
    assert np.allclose(ratio[PALETTE[CAR] > 0], ratio[0], atol=0.02)  # ... but the same hue
    # x forward is up: index 7 of 10 lands in row 2; y = iy 2 (right side) lands in column 7.
    np.testing.assert_array_equal(img[2, 7], car)
    # a road-only column shows the true road colour (ground level is unshaded)
    np.testing.assert_array_equal(pixel(img, SMALL, 0, 0), PALETTE[ROAD])
    np.testing.assert_array_equal(pixel(img, SMALL, 7, 7), PALETTE[ROAD])
    # an empty column is light grey, an invalid one hatched grey
    sem[3, 8, :] = FREE
    valid = np.ones(SMALL.shape, dtype=bool)
    valid[4, 4, :] = False
    img = bev_image(sem, SMALL, valid=valid)
    np.testing.assert_array_equal(pixel(img, SMALL, 3, 8), FREE_COLOR)
    assert any(np.array_equal(pixel(img, SMALL, 4, 4), c) for c in INVALID_COLORS)


def test_bev_ego_overlay_and_hits() -> None:
    sem = small_world()
    ego = np.zeros(SMALL.shape, dtype=bool)
    ego[2:6, 3:6, 1:3] = True  # 4 x 3 columns
    sem[5, 5, 1] = CAR  # the world reaches into the ego body at one voxel
    img = bev_image(sem, SMALL, ego=ego)
    np.testing.assert_array_equal(pixel(img, SMALL, 2, 3), EGO_COLOR)  # outline
    np.testing.assert_array_equal(pixel(img, SMALL, 5, 4), EGO_COLOR)
    inner = pixel(img, SMALL, 3, 4)  # interior: tinted towards magenta
    assert not np.array_equal(inner, PALETTE[ROAD]) and int(inner[0]) > int(PALETTE[ROAD][0]) + 60
    np.testing.assert_array_equal(pixel(img, SMALL, 5, 5), EGO_HIT_COLOR)
    np.testing.assert_array_equal(pixel(img, SMALL, 7, 7), PALETTE[ROAD])  # outside untouched


def make_clip(grid: GridSpec = TINY, frames: int = 6, history: int = 3) -> Clip:
    """A straight road along x with sidewalks, a tree, an oncoming car and the ego driving."""
    t = np.arange(frames)
    poses = np.stack([(t - (history - 1)) * 4.0, np.zeros(frames), np.zeros(frames)], axis=1).astype(np.float32)
    car_x = 20.0 - 3.0 * t
    sem = np.full((frames, *grid.shape), FREE, dtype=np.uint8)
    cx, cy = grid.xy_centers()
    sem[:, :, :, 0] = np.where(np.abs(cy) < 7.0, ROAD, SIDEWALK)[None]
    sem[:, (np.abs(cx) < 3) & (cy > 10) & (cy < 14), 1:] = VEG
    instances = np.zeros(sem.shape, dtype=np.int32)
    for k in range(frames):
        rasterise_boxes(sem[k], grid, [[car_x[k], 3.5, 0.2]], [[4.5, 2.0, 1.6]], [np.pi], CAR)
        rasterise_boxes(instances[k], grid, [[car_x[k], 3.5, 0.2]], [[4.5, 2.0, 1.6]], [np.pi], 1)
    agents = AgentTable(
        frame=t.astype(np.int32),
        id=np.ones(frames, np.int32),
        cls=np.full(frames, CAR, np.uint8),
        center=np.stack([car_x, np.full(frames, 3.5), np.full(frames, 0.2)], 1).astype(np.float32),
        size=np.tile(np.array([[4.5, 2.0, 1.6]], np.float32), (frames, 1)),
        yaw=np.full(frames, np.pi, np.float32),
        velocity=np.tile(np.array([[-6.0, 0.0]], np.float32), (frames, 1)),
    )
    return Clip(
        id="test-clip",
        grid=grid,
        semantics=sem,
        ego=stamp_ego(grid, poses),
        valid=np.ones(sem.shape, bool),
        instances=instances,
        ego_poses=poses,
        ego_speed=np.full(frames, 8.0, np.float32),
        ego_accel=np.zeros(frames, np.float32),
        command="straight",
        agents=agents,
        speed_limit=13.9,
        route=np.array([[-40.0, 0.0], [40.0, 0.0]], np.float32),
        source="test",
        history=history,
        failure=Failure("dynamic", 4, (10.0, 3.5)),
    )


def test_clip_frame_figure_and_png_size(tmp_path: Path) -> None:
    clip = make_clip()
    img = figure_to_array(clip_frame_figure(clip))
    assert img.shape == (round(PANEL_INCHES[1] * DPI), round(PANEL_INCHES[0] * DPI), 3)
    out = side_by_side_png([(clip, 0), clip], ["first", "current"], tmp_path / "pair.png")
    assert out == tmp_path / "pair.png"
    png = iio.imread(out)
    assert png.shape[:2] == (round(PANEL_INCHES[1] * DPI), round(2 * PANEL_INCHES[0] * DPI))
    assert not list(tmp_path.glob(".*"))  # no temporary left behind
    # the ego (magenta) and the car (orange, shaded) are in the picture
    flat = png[..., :3].reshape(-1, 3)
    assert (flat == EGO_COLOR).all(axis=1).any()
    assert (np.abs(flat.astype(int) - PALETTE[CAR]).sum(axis=1) < 40).any()


def test_gifs_have_one_frame_per_clip_frame(tmp_path: Path) -> None:
    clip = make_clip(frames=5)
    path = clip_gif(clip, tmp_path / "clip.gif", fps=2)
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == clip.num_frames
    # truth (5 frames) beside an "imagined" future that starts at the clip's frame `history`
    imagined = FrameSequence(
        semantics=clip.semantics[clip.history :],
        grid=clip.grid,
        ego=clip.ego[clip.history :],
        ego_poses=clip.ego_poses[clip.history :],
        start=clip.history,
        history=clip.history,
        name="imagined",
    )
    path = side_by_side_gif([clip, imagined], ["truth", "imagined"], tmp_path / "pair.gif")
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == clip.num_frames
    assert frames.shape[2] == round(2 * PANEL_INCHES[0] * DPI)


def _cli_main(monkeypatch: pytest.MonkeyPatch):
    """``adr1.cli.main``, leaving out stage CLIs other sessions have not written yet."""
    import adr1.cli as cli

    present = []
    for name in cli.STAGE_CLIS:
        try:
            importlib.import_module(name)
            present.append(name)
        except ModuleNotFoundError:
            pass
    monkeypatch.setattr(cli, "STAGE_CLIS", tuple(present))
    return cli.main


def test_cli_show_clip_png_and_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    main = _cli_main(monkeypatch)
    # clear errors: unknown suffix, missing file, unreadable file
    bad = tmp_path / "junk.npz"
    bad.write_text("not an archive")
    assert main(["show", str(bad), "--out", str(tmp_path / "x.jpg")]) == 2
    assert "unknown suffix" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x.png")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["show", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()

    clip = make_clip()
    clip_path = tmp_path / "clip.npz"
    save_clip(clip_path, clip)
    out = tmp_path / "shown.png"
    assert main(["show", str(clip_path), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    assert iio.imread(out).shape[:2] == (round(PANEL_INCHES[1] * DPI), round(PANEL_INCHES[0] * DPI))
    gif = tmp_path / "cmp.gif"
    assert main(["show", str(clip_path), "--compare", str(clip_path), "--out", str(gif)]) == 0
    assert iio.imread(gif, index=None).shape[0] == clip.num_frames
    assert main(["show", str(clip_path), "--out", str(out), "--frame", "99"]) == 2
    assert "outside" in capsys.readouterr().err


def test_cli_show_dataset_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    main = _cli_main(monkeypatch)
    store = DatasetStore.create(tmp_path / "ds", TINY, "viz-test")
    first, second = make_clip(), make_clip()
    second.id = "second-clip"
    store.add(first, "train")
    store.add(second, "val")
    out = tmp_path / "first.png"
    assert main(["show", str(tmp_path / "ds"), "--out", str(out), "--frame", "0"]) == 0
    assert out.is_file() and "wrote" in capsys.readouterr().out
    assert main(["show", str(tmp_path / "ds"), "--id", "second-clip", "--out", str(tmp_path / "s.png")]) == 0
    assert main(["show", str(tmp_path / "ds"), "--id", "nope", "--out", str(tmp_path / "n.png")]) == 2
    assert "no clip 'nope'" in capsys.readouterr().err


def test_real_occ3d_frame_histogram(occ3d_sample: Path) -> None:
    with np.load(occ3d_sample) as d:
        sem, cam = d["semantics"], d["mask_camera"].astype(bool)
    img = bev_image(sem, OCC3D)
    flat = img.reshape(-1, 3)
    background = (flat == FREE_COLOR).all(axis=1) | (flat == 255).all(axis=1)
    colours, counts = np.unique(flat[~background], axis=0, return_counts=True)
    top = colours[np.argmax(counts)]
    # the real histogram: road (8128 columns at z 0, unshaded) beats vegetation (3990, shaded by height)
    assert any(np.array_equal(top, PALETTE[c]) for c in (ROAD, VEG))
    np.testing.assert_array_equal(top, PALETTE[ROAD])
    # the ego position (origin) is on the road, the front (x = +39 m) is up
    np.testing.assert_array_equal(pixel(img, OCC3D, 100, 100), PALETTE[ROAD])
    # with the camera mask most of the far field becomes "unknown" hatching
    img_cam = bev_image(sem, OCC3D, valid=cam)
    hatched = sum(int((img_cam.reshape(-1, 3) == c).all(axis=1).sum()) for c in INVALID_COLORS)
    assert hatched > 0.3 * OCC3D.shape[0] * OCC3D.shape[1]


def test_cli_show_occ3d(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys, occ3d_sample: Path) -> None:
    main = _cli_main(monkeypatch)
    out = tmp_path / "occ3d.png"
    assert main(["show", str(occ3d_sample), "--out", str(out), "--camera-mask"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    png = iio.imread(out)
    assert png.shape[:2] == (round(PANEL_INCHES[1] * DPI), round(PANEL_INCHES[0] * DPI))
    assert (png[..., :3].reshape(-1, 3) == INVALID_COLORS[0]).all(axis=1).any()
