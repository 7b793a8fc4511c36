"""The GPU path: ``python -m adr1``, one ``--device`` on every model command, bf16 autocast only on CUDA,
DDP for the tokenizer (two gloo ranks = one process on the whole batch), rank 0 alone reports, and
``scripts/setup.sh`` keeps an installed torch.

No GPU here: the CUDA side is checked as far as what is *requested* (the device name resolved with
``torch.cuda`` stubbed, the autocast context asked for), never by faking a CUDA run.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file

import adr1.world_model.train_tokenizer as tokenizer_module
from adr1.cli import build_parser, main
from adr1.data.store import DatasetStore
from adr1.planning.ego_mlp import EgoMLPConfig, train_ego_mlp
from adr1.planning.registry import pretraining
from adr1.train.device import autocast, resolve_device, to_device
from adr1.train.metrics import METRICS_FILE
from adr1.world_model.presets import TOKENIZER_TRAINING, TokenizerConfig
from adr1.world_model.train_tokenizer import train_tokenizer
from helpers.ddp import free_port, leave_rank

ROOT = Path(__file__).resolve().parents[1]
MODEL_COMMANDS = ("train-tokenizer", "train-world-model", "pretrain-policy", "refine", "rfb", "evaluate")
"""Every sub-command that runs a learned model (the demo passes its stages' defaults through)."""


def _env() -> dict[str, str]:
    """The environment of a child ``adr1``: this tree's sources first, one thread per process."""
    return {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1"}


def _subcommand_help(name: str) -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices[name].format_help()


# --- python -m adr1, --device ----------------------------------------------------------------------


def test_python_m_adr1_is_the_adr1_command():
    done = subprocess.run([sys.executable, "-m", "adr1", "--help"], capture_output=True, text=True, env=_env(), timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: adr1") and "train-tokenizer" in done.stdout


@pytest.mark.parametrize("command", MODEL_COMMANDS)
def test_every_model_command_takes_device_with_the_one_default(command):
    text = " ".join(_subcommand_help(command).split())
    assert "--device DEVICE" in text and "auto (cuda when torch sees a GPU, else cpu)" in text and "(default: auto)" in text


def test_a_bad_device_name_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train-tokenizer", "--data", "d", "--out", "o", "--device", "gpu"])
    assert exit_.value.code == 2
    assert "device must be auto, cpu, cuda or cuda:N (N a GPU index), got 'gpu'" in capsys.readouterr().err


def test_resolve_device_without_a_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu") == resolve_device("cpu")
    with pytest.raises(ValueError, match=r"device 'cuda:1': this torch .* sees no CUDA GPU; use --device cpu or auto"):
        resolve_device("cuda:1")
    with pytest.raises(ValueError, match="got 'cuda:x'"):
        resolve_device("cuda:x")


def test_resolve_device_picks_the_local_rank_gpu(monkeypatch):
    current: list[torch.device] = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 6)
    monkeypatch.setattr(torch.cuda, "set_device", current.append)
    monkeypatch.delenv("LOCAL_RANK", raising=False)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda", local_rank=1) == torch.device("cuda", 1)
    monkeypatch.setenv("LOCAL_RANK", "3")  # torchrun's rank on this node wins
    assert resolve_device("auto", local_rank=1) == torch.device("cuda", 3)
    assert resolve_device("cuda:5") == torch.device("cuda", 5)  # an explicit index is kept
    assert current == [torch.device("cuda", i) for i in (0, 1, 3, 5)]
    with pytest.raises(ValueError, match=r"device 'cuda:6': torch sees 6 CUDA GPU\(s\) here, cuda:0 .. cuda:5"):
        resolve_device("cuda:6")


def test_to_device_moves_modules_only():
    layer = torch.nn.Linear(2, 2)
    assert to_device(layer, "cpu") is layer and layer.weight.device.type == "cpu"
    planner = object()
    assert to_device(planner, "cuda:7") is planner  # not a module: untouched, the name not even resolved


# --- bf16 autocast ---------------------------------------------------------------------------------


def test_autocast_is_requested_for_cuda_only(monkeypatch):
    requested: list[dict] = []
    monkeypatch.setattr(torch, "autocast", lambda **kwargs: requested.append(kwargs) or contextlib.nullcontext())
    assert isinstance(autocast(torch.device("cpu")), contextlib.nullcontext)
    assert isinstance(autocast(torch.device("cuda", 0), enabled=False), contextlib.nullcontext)
    assert requested == []
    autocast(torch.device("cuda", 0))
    assert requested == [{"device_type": "cuda", "dtype": torch.bfloat16}]


def _spy_autocast(monkeypatch, module) -> list[tuple[str, bool]]:
    """Record every (device, enabled) a trainer module asks :func:`autocast` for; ``torch.autocast`` itself must not run."""
    calls: list[tuple[str, bool]] = []

    def spy(device, enabled=True):
        calls.append((str(device), enabled))
        return autocast(device, enabled)

    def refuse(**kwargs):
        raise AssertionError(f"torch.autocast entered on the CPU: {kwargs}")

    monkeypatch.setattr(module, "autocast", spy)
    monkeypatch.setattr(torch, "autocast", refuse)
    return calls


def test_cpu_training_steps_ask_for_autocast_and_never_enter_it(tiny_dataset: DatasetStore, tmp_path, monkeypatch):
    calls = _spy_autocast(monkeypatch, tokenizer_module)
    config = _decomposable_config(tiny_dataset)
    train_tokenizer(
        tiny_dataset, tmp_path / "tok", config, replace(TOKENIZER_TRAINING, steps=2, batch_size=2), False, validation_frames=0, device="cpu"
    )
    assert calls == [("cpu", True), ("cpu", True)]

    import adr1.planning.ego_mlp as ego_module

    calls = _spy_autocast(monkeypatch, ego_module)
    settings = replace(pretraining("ego-mlp"), steps=1, batch_size=4, bf16=False)
    train_ego_mlp(tiny_dataset, tmp_path / "mlp", EgoMLPConfig(hidden=8, depth=1), settings, progress=False, device="cpu")
    assert calls == [("cpu", False)]


def test_bf16_is_a_training_setting_a_resumed_run_may_change():
    assert TOKENIZER_TRAINING.bf16 is True
    assert "bf16" in TOKENIZER_TRAINING.to_dict() and "bf16" not in TOKENIZER_TRAINING.resume_key()
    assert "--bf16 [BOOL]" in _subcommand_help("train-world-model")


# --- DDP ------------------------------------------------------------------------------------------


def _decomposable_config(store: DatasetStore) -> TokenizerConfig:
    """A small tokenizer whose loss decomposes over frames: no Lovász term, no k-means start, no dead-code re-seeding (and, trained
    in the anchor frame, every procedural frame fully valid; ego-centred frames differ in their valid voxels)."""
    return TokenizerConfig(
        name="small",
        grid=store.grid,
        class_embed_dim=4,
        widths=(8, 8),
        latent_dim=8,
        codebook_size=16,
        vq_kmeans_init=False,
        vq_dead_code_ratio=0.0,
        lovasz_weight=0.0,
    )


def _tokenizer_rank(rank: int, world: int, port: int, data: str, out: str, steps: int) -> None:
    """One rank as torchrun starts it (its environment variables) training the decomposable tokenizer."""
    torch.set_num_threads(1)
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    store = DatasetStore.open(data)
    settings = replace(TOKENIZER_TRAINING, steps=steps, batch_size=4, checkpoint_every=steps)
    train_tokenizer(store, out, _decomposable_config(store), settings, progress=False, validation_frames=0, device="cpu", frame="anchor")
    leave_rank()


def test_two_gloo_ranks_train_the_tokenizer_as_one_process_on_the_whole_batch(tiny_dataset: DatasetStore, tmp_path):
    steps = 2
    mp.spawn(_tokenizer_rank, args=(2, free_port(), str(tiny_dataset.root), str(tmp_path / "ddp"), steps), nprocs=2)
    single = tmp_path / "single"
    settings = replace(TOKENIZER_TRAINING, steps=steps, batch_size=4, checkpoint_every=steps)
    train_tokenizer(
        tiny_dataset,
        single,
        _decomposable_config(tiny_dataset),
        settings,
        progress=False,
        validation_frames=0,
        device="cpu",
        frame="anchor",
    )
    ddp, one = (load_file(folder / f"model-{steps:06d}.safetensors") for folder in (tmp_path / "ddp", single))
    assert ddp.keys() == one.keys()
    for name in one:
        # The codebook follows an EMA of sums over the ranks, the weights AdamW steps of averaged gradients: the same
        # numbers, summed in another order (AdamW turns a rounding gap on a near-zero gradient into up to one lr).
        assert torch.allclose(ddp[name].float(), one[name].float(), atol=TOKENIZER_TRAINING.lr, rtol=1e-4), name
    records = [[json.loads(line) for line in (folder / METRICS_FILE).read_text().splitlines()] for folder in (tmp_path / "ddp", single)]
    assert [r["step"] for r in records[0]] == [1, 2]
    for a, b in zip(*records):
        assert a.keys() == b.keys()
        for key in a:
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key


def _torchrun(*args: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "adr1", *args]
    return subprocess.run(command, capture_output=True, text=True, env=_env(), timeout=540, check=False)


def test_torchrun_m_adr1_trains_with_two_gloo_processes_and_rank_0_reports(tiny_dataset: DatasetStore, tmp_path):
    tokenizer = tmp_path / "tok"
    common = ("--steps", "2", "--batch-size", "2", "--device", "cpu", "--quiet")
    done = _torchrun("train-tokenizer", "--data", str(tiny_dataset.root), "--out", str(tokenizer), "--validation-frames", "2", *common)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count(f"wrote {tokenizer}\n") == 1 and done.stdout.count("step 2: loss") == 1
    assert done.stdout.count("validation reconstruction") == 1
    assert sorted(p.name for p in tokenizer.glob("*.safetensors")) == ["model-000002.safetensors", "train_state-000002.safetensors"]
    assert [json.loads(line)["step"] for line in (tokenizer / METRICS_FILE).read_text().splitlines()] == [1, 2]

    world_model = tmp_path / "wm"
    done = _torchrun(
        "train-world-model",
        *("--data", str(tiny_dataset.root), "--tokenizer", str(tokenizer), "--out", str(world_model)),
        *("--no-counterfactual", "--no-fidelity", *common),
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count(f"wrote {world_model} ") == 1 and done.stdout.count("step 2: loss") == 1
    assert sorted(p.name for p in world_model.glob("*.safetensors")) == ["model-000002.safetensors", "train_state-000002.safetensors"]
    assert json.loads((world_model / "config.json").read_text())["step"] == 2


# --- scripts/setup.sh ------------------------------------------------------------------------------

FAKE_PYTHON = """#!/usr/bin/env bash
# Stands in for .venv/bin/python: logs its arguments; 'import torch' works only when TORCH_VERSION is set.
echo "$*" >> "$LOG"
if [ "$1" = "-c" ]; then
  [ -n "${TORCH_VERSION:-}" ] || exit 1
  echo "$TORCH_VERSION CUDA 12.8"
fi
"""


@pytest.mark.parametrize("installed", ["2.9.1+cu128", None])
def test_setup_keeps_an_installed_torch_and_installs_the_pin_otherwise(tmp_path, installed):
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "setup.sh", tmp_path / "scripts" / "setup.sh")
    python = tmp_path / ".venv" / "bin" / "python"
    python.parent.mkdir(parents=True)
    python.write_text(FAKE_PYTHON)
    python.chmod(0o755)
    log = tmp_path / "calls.log"
    env = {**os.environ, "LOG": str(log), **({"TORCH_VERSION": installed} if installed else {})}
    done = subprocess.run(["bash", "scripts/setup.sh"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    calls = log.read_text()
    if installed:
        assert f"keeping the torch installed in .venv: {installed} CUDA 12.8" in done.stdout
        assert "torch==2.13.0" not in calls
    else:
        assert "installed torch==2.13.0 (no torch was importable in .venv)" in done.stdout
        assert "-m pip install --quiet torch==2.13.0" in calls
    assert calls.rstrip().endswith("-m pip install --quiet -e .[test]")


def test_ci_installs_the_pin_first():
    ci = (ROOT / ".ci" / "run").read_text()
    assert "rm -rf .venv" in ci and ci.index("rm -rf .venv") < ci.index("bash scripts/test.sh")
    assert "bash scripts/setup.sh" in (ROOT / "scripts" / "test.sh").read_text()
