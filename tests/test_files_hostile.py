"""Hostile files and kills: bombs refused before anything is allocated, checkpoints validated, resume exact at every kill point.

Every refusal is one line naming the file (and the field or tensor) and reads no more than a
header; a run killed at any rename (``os.replace``, where atomic writes commit) and rerun leaves
the same bytes as an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tracemalloc
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from adr1.cli import main
from adr1.config import ConfigError
from adr1.data.clip_io import load_clip, save_clip
from adr1.data.store import DatasetStore, StoreError
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import MAX_JSON_DEPTH, json_depth, read_json_object
from adr1.io.npz import ClipFileError, NpzReader, npz_bytes
from adr1.occ3d.frame import load_occ3d_labels
from adr1.planning.diffusion.dit import DiTConfig, DiTPlanner
from adr1.planning.ego_mlp import EgoMLP, EgoMLPConfig, EgoMLPPlanner
from adr1.train.checkpoint import CONFIG_FILE, CheckpointError, read_config, save_checkpoint
from adr1.train.loop import apply_update, fit
from adr1.train.metrics import METRICS_FILE, MetricsFileError, read_metrics
from adr1.train.settings import TrainSettings
from adr1.world_model.checkpoint import KIND, KIND_KEY, WorldModelCheckpointError, load_iwm
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import TOKENIZER_TRAINING, ForecasterConfig, TokenizerConfig
from adr1.world_model.tokenizer import SceneTokenizer
from adr1.world_model.train_tokenizer import load_tokenizer, save_tokenizer, train_tokenizer
from helpers.data_clips import GRID, make_clip

SMALL = TokenizerConfig.from_dict(
    {
        "name": "small",
        "grid": {"shape": [16, 16, 4], "voxel": [1.0, 1.0, 1.0], "range_min": [-8.0, -8.0, -1.0]},
        "class_embed_dim": 4,
        "widths": [8, 8],
        "latent_dim": 8,
        "codebook_size": 16,
    }
)


# -- helpers -----------------------------------------------------------------------------------------------------


def npy_header(shape: tuple[int, ...], dtype: str = "|u1") -> bytes:
    """The ``.npy`` header of an array of ``shape`` and ``dtype``, without its data."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def zip_of(members: dict[str, bytes]) -> bytes:
    """A deflated zip of ``<key>.npy`` members with the given bytes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for key, data in members.items():
            zf.writestr(f"{key}.npy", data)
    return buffer.getvalue()


def replace_member(path: Path, key: str, data: bytes) -> None:
    """Rewrite the npz at ``path`` with member ``key`` holding ``data`` (the other members as they were)."""
    with zipfile.ZipFile(path) as zf:
        members = {name.removesuffix(".npy"): zf.read(name) for name in zf.namelist()}
    path.write_bytes(zip_of({**members, key: data}))


def peak_bytes(call) -> tuple[BaseException, int]:
    """The exception ``call()`` raises and the peak of Python memory (tracemalloc, numpy included) while it ran."""
    tracemalloc.start()
    try:
        call()
    except BaseException as err:
        return err, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    raise AssertionError("no error raised")


def one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The CLI's stderr for ``argv``, asserted to be one error line and exit status 2."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and err.startswith(f"adr1 {argv[0]}: error: ")
    return err


def edit_json(path: Path, edit) -> None:
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


# -- bombs -------------------------------------------------------------------------------------------------------


def test_an_npy_header_declaring_800_tb_is_refused_before_anything_is_allocated(tmp_path):
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    replace_member(path, "semantics", npy_header((800_000, 1000, 1000, 1000)))
    err, peak = peak_bytes(lambda: load_clip(path))
    assert isinstance(err, ClipFileError) and peak < 2**20
    assert str(err) == (
        f"file {path}: field 'semantics' declares uint8[800000, 1000, 1000, 1000], 800,000,000,000,000 bytes, "
        "beyond the limit of 268,435,456 bytes; not read"
    )


def test_a_clip_field_of_another_shape_than_its_grid_is_refused_before_it_is_decompressed(tmp_path):
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.zeros((10, 8, 8, 40_000), np.uint8))  # 25.6 MB of zeros, deflated to about 25 kB
    replace_member(path, "semantics", buffer.getvalue())
    assert path.stat().st_size < 100_000
    err, peak = peak_bytes(lambda: load_clip(path))
    assert isinstance(err, ClipFileError) and peak < 2**20
    assert str(err) == (
        f"file {path}: field 'semantics' declares shape [10, 8, 8, 40000], not [10, 8, 8, 4] "
        f"(the 10 frames of 'ego_poses' on grid {GRID.describe()}); not read"
    )


def test_an_occ3d_labels_file_declaring_6_tb_or_expanding_tenfold_is_refused_on_its_headers(tmp_path, capsys):
    path = tmp_path / "labels.npz"
    path.write_bytes(zip_of({k: npy_header((20_000, 20_000, 16_000)) for k in ("semantics", "mask_lidar", "mask_camera")}))
    err, peak = peak_bytes(lambda: load_occ3d_labels(path))
    assert isinstance(err, ClipFileError) and peak < 2**20 and "field 'semantics' declares uint8[20000, 20000, 16000]" in str(err)
    # 6.4 MB of zeros in a 6 kB archive: refused by its declared shape, before it is decompressed
    zeros = np.zeros((200, 200, 160), np.uint8)
    path.write_bytes(npz_bytes({"semantics": zeros, "mask_lidar": zeros, "mask_camera": zeros}))
    assert path.stat().st_size < 100_000
    err, peak = peak_bytes(lambda: load_occ3d_labels(path))
    assert peak < 2**20 and str(err) == (
        f"file {path}: field 'semantics' must be uint8[200, 200, 16] (the Occ3D grid), got uint8[200, 200, 160]"
    )
    err = one_line_error(["show", str(path), "--out", str(tmp_path / "x.png")], capsys)
    assert "labels.npz: field 'semantics' must be uint8[200, 200, 16]" in err


def test_a_field_beyond_the_cap_is_refused_before_it_is_decompressed(tmp_path):
    path = tmp_path / "a.npz"
    path.write_bytes(npz_bytes({"big": np.zeros(4096, np.uint8), "small": np.arange(3)}))
    with NpzReader(path, max_bytes=1000) as reader:
        assert reader.declared("small") == (np.dtype(int), (3,)) and reader.get("small").tolist() == [0, 1, 2]
        for read in (reader.declared, reader.get):
            with pytest.raises(ClipFileError, match=r"a\.npz: field 'big' declares uint8\[4096\], 4,096 bytes, beyond the limit of 1,000"):
                read("big")


def test_a_member_whose_size_disagrees_with_its_header_is_refused(tmp_path):
    path = tmp_path / "a.npz"
    path.write_bytes(zip_of({"x": npy_header((10,)) + bytes(1000)}))
    with NpzReader(path) as reader, pytest.raises(ClipFileError) as caught:
        reader.get("x")
    assert str(caught.value) == (
        f"file {path}: field 'x' declares uint8[10] (10 bytes) but its zip member holds 1,000 bytes of data (corrupt or altered)"
    )
    path.write_bytes(zip_of({"x": npy_header((1,), "|O")}))
    with NpzReader(path) as reader, pytest.raises(ClipFileError, match="field 'x' holds Python objects"):
        reader.get("x")


def test_read_fields_equal_what_numpy_reads(tmp_path):
    arrays = {
        "f": np.asfortranarray(np.arange(12.0).reshape(3, 4)),
        "big_endian": np.arange(5, dtype=">i4"),
        "empty": np.zeros((0, 3)),
        "scalar": np.array(7),
        "text": np.array(["a", "bc"]),
    }
    path = tmp_path / "a.npz"
    np.savez_compressed(path, **arrays)
    with NpzReader(path) as reader, np.load(path) as npz:
        for key in arrays:
            got = reader.get(key)
            assert got.dtype == npz[key].dtype and got.shape == npz[key].shape and np.array_equal(got, npz[key]), key
            assert got.flags.writeable


def test_a_manifest_line_of_200000_brackets_is_one_line_naming_file_and_line(tmp_path, capsys):
    root = tmp_path / "store"
    DatasetStore.create(root, GRID, "hostile").add(make_clip(), "train")
    with open(root / "manifest.jsonl", "a") as f:
        f.write("[" * 200_000 + "]" * 200_000 + "\n")
    lines = (root / "manifest.jsonl").read_text().count("\n")
    with pytest.raises(StoreError) as caught:
        DatasetStore.open(root)
    assert str(caught.value) == f"{root / 'manifest.jsonl'} line {lines}: not accepted as JSON: nested deeper than {MAX_JSON_DEPTH} levels"
    assert "manifest.jsonl line" in one_line_error(["show", str(root), "--out", str(tmp_path / "x.png")], capsys)


@pytest.mark.parametrize("depth", [MAX_JSON_DEPTH + 1, 200_000])
def test_json_files_nested_too_deeply_are_refused(tmp_path, depth):
    path = tmp_path / "pdm.json"
    path.write_text('{"rows": ' + "[" * depth + "]" * depth + "}")
    with pytest.raises(ValueError, match=rf"pdm\.json: not accepted as JSON: nested deeper than {MAX_JSON_DEPTH} levels"):
        read_json_object(path, ValueError, "missing")
    assert json_depth({"a": [[1], []], "b": 2}) == 3 and json_depth(5) == 0


def test_a_json_file_beyond_the_size_cap_is_not_read(tmp_path):
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"pad": "x" * 2000}))
    with pytest.raises(ValueError, match=r"config\.json: larger than 1000 bytes"):
        read_json_object(path, ValueError, "missing", max_bytes=1000)


def test_a_metrics_log_with_a_bad_line_names_it_and_a_torn_last_line_is_dropped(tmp_path):
    (tmp_path / METRICS_FILE).write_text('{"step": 1}\n' + "[" * 100 + "]" * 100 + '\n{"step": 3}\n{"step": 4, "lo')
    with pytest.raises(MetricsFileError, match=rf"{METRICS_FILE}: line 2: not accepted as JSON"):
        read_metrics(tmp_path, 10)
    (tmp_path / METRICS_FILE).write_text('{"step": 1}\n{"step": true}\n')
    with pytest.raises(MetricsFileError, match="line 2 is not a metrics record with an integer 'step'"):
        read_metrics(tmp_path, 10)
    (tmp_path / METRICS_FILE).write_text('{"step": 1}\n{"step": 2}\n{"step": 3, "lo')
    assert read_metrics(tmp_path, 10) == [{"step": 1}, {"step": 2}]


# -- checkpoints -------------------------------------------------------------------------------------------------


def ego_checkpoint(folder: Path, weights_edit=None) -> Path:
    """An ego-mlp checkpoint of hidden 8 at step 3."""
    config = EgoMLPConfig(hidden=8)
    torch.manual_seed(0)
    weights = {k: v.detach().clone() for k, v in EgoMLP(config).state_dict().items()}
    if weights_edit is not None:
        weights_edit(weights)
    return save_checkpoint(folder, {"planner": "ego-mlp", "step": 3, "model": config.to_dict()}, weights)


def test_a_config_field_of_the_wrong_type_names_file_and_field(tmp_path, tiny_dataset, capsys):
    folder = ego_checkpoint(tmp_path / "ego")
    edit_json(folder / CONFIG_FILE, lambda c: c["model"].update(hidden="64"))
    with pytest.raises(ConfigError) as caught:
        EgoMLPPlanner.from_checkpoint(folder)
    assert str(caught.value) == f"{folder / CONFIG_FILE}: key 'model': field 'hidden': expected an integer, got '64'"
    argv = ["evaluate", "--planner", str(folder), "--data", str(tiny_dataset.root), "--out", str(tmp_path / "eval")]
    assert "field 'hidden': expected an integer" in one_line_error(argv, capsys)


def test_an_absurd_size_is_refused_before_the_model_is_allocated(tmp_path):
    folder = ego_checkpoint(tmp_path / "ego")
    edit_json(folder / CONFIG_FILE, lambda c: c["model"].update(hidden=262144))  # 256 GiB of float32 weights
    with pytest.raises(CheckpointError) as caught:
        EgoMLPPlanner.from_checkpoint(folder)
    assert str(caught.value).startswith(
        f"{folder / 'model-000003.safetensors'}: weights do not fit the config in {folder / CONFIG_FILE}: "
        "tensor 'net.0.weight' is [8, 17] there, [262144, 17] by the config; tensor 'net.0.bias' is [8] there, [262144] by"
    )


def test_a_size_allocated_without_weights_is_bounded(tmp_path):
    DiTPlanner(DiTConfig()).save(tmp_path, step=1)
    edit_json(tmp_path / CONFIG_FILE, lambda c: c["model"].update(diffusion_timesteps=10**10))  # an 80 GB schedule
    with pytest.raises(ConfigError) as caught:
        DiTPlanner.from_checkpoint(tmp_path)
    assert str(caught.value) == (
        f"{tmp_path / CONFIG_FILE}: key 'model': DiTConfig.diffusion_timesteps must be at most 100,000, got 10000000000"
    )


def test_a_world_model_of_absurd_width_is_refused_naming_the_tensor(tmp_path):
    forecaster = ForecasterConfig(name="small", d_model=16, heads=2, encoder_layers=1, decoder_layers=1, tag_channels=4)
    model = ImpartialWorldModel(SceneTokenizer(SMALL), forecaster)
    meta = {KIND_KEY: KIND, "step": 1, "tokenizer": SMALL.to_dict(), "forecaster": forecaster.to_dict()}
    save_checkpoint(tmp_path, meta, model.state_dict(), kind_key=KIND_KEY)
    assert load_iwm(tmp_path).config == forecaster
    edit_json(tmp_path / CONFIG_FILE, lambda c: c["forecaster"].update(d_model=262144))
    with pytest.raises(WorldModelCheckpointError, match=r"weights do not fit the config in .*config\.json: tensor 'forecaster\..*262144"):
        load_iwm(tmp_path)


def test_nan_or_infinite_weights_are_refused_naming_the_tensor(tmp_path, tiny_dataset, capsys):
    folder = ego_checkpoint(tmp_path / "ego", lambda w: w["net.2.bias"].__setitem__(0, float("nan")))
    with pytest.raises(CheckpointError) as caught:
        EgoMLPPlanner.from_checkpoint(folder)
    assert str(caught.value) == (
        f"{folder / 'model-000003.safetensors'}: tensor 'net.2.bias' holds 1 NaN or infinite values of 8; "
        "the checkpoint is unusable (did its training diverge?)"
    )
    argv = ["evaluate", "--planner", str(folder), "--data", str(tiny_dataset.root), "--out", str(tmp_path / "eval")]
    assert "tensor 'net.2.bias' holds 1 NaN" in one_line_error(argv, capsys)
    tokenizer = SceneTokenizer(SMALL)
    with torch.no_grad():
        next(tokenizer.parameters()).view(-1)[:2] = float("inf")
    save_tokenizer(tmp_path / "tok", tokenizer)
    with pytest.raises(CheckpointError, match=r"model-000000\.safetensors: tensor '.*' holds 2 NaN or infinite values"):
        load_tokenizer(tmp_path / "tok")


@pytest.mark.parametrize(("step", "message"), [(-5, "must be a count of training steps \\(>= 0\\), got -5"), (True, "must be a int")])
def test_a_negative_or_boolean_step_is_refused(tmp_path, step, message):
    save_tokenizer(tmp_path, SceneTokenizer(SMALL), step=5)
    edit_json(tmp_path / CONFIG_FILE, lambda c: c.update(step=step))
    with pytest.raises(CheckpointError, match=rf"{CONFIG_FILE}: key 'step' {message}"):
        load_tokenizer(tmp_path)


# -- kill points -------------------------------------------------------------------------------------------------


class Killed(BaseException):
    """The process died (raised by a patched ``os.replace``)."""


def run_killed_at(monkeypatch: pytest.MonkeyPatch, kill_at: int | None, run) -> list[str]:
    """``run()`` with ``os.replace`` dying at its ``kill_at``-th call (1-based; ``None``: never); returns the renamed files' names.

    From the kill on, ``os.unlink`` does nothing, so the temporary file of the interrupted
    write stays behind as it does when a process is killed.
    """
    real_replace, real_unlink, renamed = os.replace, os.unlink, []

    def replace_or_die(src, dst):
        renamed.append(Path(dst).name)
        if len(renamed) == kill_at:
            raise Killed(f"killed renaming {dst}")
        real_replace(src, dst)

    def unlink_unless_dead(path, *args, **kwargs):
        if len(renamed) != kill_at:
            real_unlink(path, *args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(os, "replace", replace_or_die)
        patch.setattr(os, "unlink", unlink_unless_dead)
        with contextlib.suppress(Killed):
            run()
    return renamed


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


class Line:
    """A :class:`~adr1.train.loop.Trainer` fitting y = 2x, writing one more file per checkpoint and its curve, as the real trainers do."""

    kind_key, kind, name = "planner", "line", "line"

    def __init__(self, out: Path) -> None:
        torch.manual_seed(0)
        self.model, self.out = torch.nn.Linear(1, 1), out
        self.generators = {"batches": torch.Generator().manual_seed(1)}

    def parameters(self):
        return self.model.parameters()

    def fingerprint(self):
        return {"model": {"width": 1}}

    def begin(self, start):
        pass

    def train_step(self, step, optimizer):
        x = torch.rand(4, 1, generator=self.generators["batches"]) + 0.01 * torch.randn(4, 1)
        loss = ((self.model(x) - 2 * x) ** 2).mean()
        apply_update(loss, optimizer, list(self.model.parameters()), grad_clip=None)
        return {"loss": float(loss.detach())}

    def checkpoint_extra(self, step, record, final):
        atomic_write_bytes(self.out / "quality.json", json.dumps({"step": step}).encode())
        return {}

    def postfix(self, record):
        return {}

    def plot(self, records, out):
        atomic_write_bytes(out / "curve.txt", json.dumps([r["loss"] for r in records]).encode())


def test_a_run_killed_at_any_rename_and_again_while_resuming_ends_with_the_same_bytes(tmp_path, monkeypatch):
    settings = TrainSettings(steps=4, batch_size=4, lr=0.1, seed=0, checkpoint_every=2)

    def train(out: Path) -> None:
        fit(Line(out), out, settings, progress=False)

    train(tmp_path / "whole")
    expected = folder_bytes(tmp_path / "whole")
    renames = run_killed_at(monkeypatch, None, lambda: train(tmp_path / "count"))
    assert renames == [
        METRICS_FILE,
        *(["quality.json", "model-000002.safetensors", "train_state-000002.safetensors", CONFIG_FILE]),
        "quality.json",
        "model-000004.safetensors",
        "train_state-000004.safetensors",
        CONFIG_FILE,
        "curve.txt",
    ]
    for n in range(1, len(renames) + 1):
        out = tmp_path / f"killed-{n}"
        run_killed_at(monkeypatch, n, lambda: train(out))  # noqa: B023 (called at once)
        assert any(p.name.endswith(".tmp") for p in out.iterdir())  # the interrupted write's leftover
        run_killed_at(monkeypatch, 1, lambda: train(out))  # noqa: B023 (the rerun killed at its first rename: the log cut back)
        train(out)
        assert folder_bytes(out) == expected, f"killed at rename {n} ({renames[n - 1]})"
    assert [r["step"] for r in read_metrics(tmp_path / "whole", 10)] == [1, 2, 3, 4]


def test_train_tokenizer_killed_committing_or_rewriting_its_log_resumes_to_the_same_bytes(tiny_dataset, tmp_path, monkeypatch):
    config = replace(SMALL, grid=tiny_dataset.grid)
    settings = replace(TOKENIZER_TRAINING, steps=2, checkpoint_every=1, batch_size=1, seed=3)

    def train(out: Path) -> None:
        train_tokenizer(tiny_dataset, out, config, settings, progress=False, validation_frames=1)

    renames = run_killed_at(monkeypatch, None, lambda: train(tmp_path / "whole"))
    expected = folder_bytes(tmp_path / "whole")
    assert sorted(expected) == [
        "config.json",
        "loss_curve.png",
        METRICS_FILE,
        "model-000002.safetensors",
        "quality.json",
        "train_state-000002.safetensors",
    ]
    first = tmp_path / "killed-first-commit"
    run_killed_at(monkeypatch, renames.index(CONFIG_FILE) + 1, lambda: train(first))  # committing step 1: nothing committed
    assert not (first / CONFIG_FILE).exists()
    train(first)
    assert folder_bytes(first) == expected
    out = tmp_path / "killed"
    run_killed_at(monkeypatch, len(renames) - 1, lambda: train(out))  # committing step 2: step 1 stays, the log holds steps 1, 2
    assert read_config(out, "tokenizer")["step"] == 1 and len(read_metrics(out, 10)) == 2
    assert run_killed_at(monkeypatch, 1, lambda: train(out)) == [METRICS_FILE]  # the rerun killed cutting the log back to step 1
    train(out)
    assert folder_bytes(out) == expected
