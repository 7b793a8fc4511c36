"""Every failure of ``adr1`` is one line naming the culprit, a non-zero exit and no traceback.

Covers: usage errors (no abbreviations, did you mean, range-checked counts), our errors and
``OSError`` (without Python's ``[Errno N]`` framing), unexpected errors, Ctrl-C (how to resume, exit
130), ``--out`` that is or lies inside an input (nothing overwritten), ``--help`` without Sphinx
markup and with defaults, and a probe of every sub-command on a missing / empty / wrong-type input.
"""

from __future__ import annotations

import errno
import importlib
import inspect
import json
import os
import pkgutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import adr1
import adr1.compare.cli
import adr1.demo.pipeline
import adr1.world.cli
from adr1.cli import RESUMABLE, build_parser, main
from adr1.errors import Adr1Error, did_you_mean, os_error_text
from adr1.io.paths import OutputPathError, check_out_outside
from adr1.planning.registry import planner_by_name
from adr1.world_model import load_world_model
from adr1.world_model.presets import tokenizer_preset


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``adr1 ARGV``'s exit code and its stderr, which must be a single line without a traceback."""
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    err = capsys.readouterr().err
    assert err.endswith("\n") and len(err.splitlines()) == 1, err
    assert "Traceback" not in err and "[Errno" not in err, err
    return code, err.strip()


def subcommands() -> dict:
    return build_parser()._subparsers._group_actions[0].choices


def test_every_error_class_of_adr1_derives_from_adr1_error():
    classes = set()
    for info in pkgutil.walk_packages(adr1.__path__, "adr1."):
        module = importlib.import_module(info.name)
        members = inspect.getmembers(module, inspect.isclass)
        classes |= {c for _, c in members if issubclass(c, BaseException) and c.__module__.startswith("adr1")}
    assert {c.__name__ for c in classes} >= {"DemoError", "StoreError", "ConfigError", "OutputPathError"}
    assert [c.__name__ for c in classes if not issubclass(c, Adr1Error)] == []


def test_our_errors_and_os_errors_are_one_line_with_exit_2(tmp_path, monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise adr1.demo.pipeline.DemoError("stage 'rfb' needs\nthe world models")

    monkeypatch.setattr(adr1.demo.pipeline, "run_demo", fail)
    assert run(["demo", "--minimal", "--out", str(tmp_path / "d")], capsys) == (2, "adr1 demo: error: stage 'rfb' needs the world models")
    missing = tmp_path / "a.json"
    assert run(["compare", str(missing), str(missing)], capsys) == (2, f"adr1 compare: error: {missing}: no such result file")

    def no_file(*args, **kwargs):
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), "logs/x.npz")

    monkeypatch.setattr(adr1.compare.cli, "compare_files", no_file)
    assert run(["compare", "a", "b"], capsys) == (2, "adr1 compare: error: no such file or folder: logs/x.npz")


def test_os_error_text_drops_the_errno_framing():
    assert os_error_text(PermissionError(errno.EACCES, os.strerror(errno.EACCES), "logs/x")) == "permission denied: logs/x"
    ours = FileNotFoundError(errno.ENOENT, "not a dataset store (no dataset.json)", "d")
    assert os_error_text(ours) == "d: not a dataset store (no dataset.json)"
    assert os_error_text(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))) == "no space left on the device"
    with pytest.raises(FileExistsError) as raised:
        Path(__file__).mkdir(exist_ok=True)
    assert os_error_text(raised.value) == f"already exists and is not a folder: {__file__}"
    assert os_error_text(FileNotFoundError("x does not exist")) == "x does not exist"


def test_an_unexpected_error_is_one_line_naming_its_type_and_origin(monkeypatch, capsys):
    def bug(*args, **kwargs):
        return {}["stages"]

    monkeypatch.setattr(adr1.compare.cli, "compare_files", bug)
    code, err = run(["compare", "a", "b"], capsys)
    assert code == 1
    assert err.startswith("adr1 compare: error: unexpected KeyError: 'stages' at test_cli_errors.py:")
    assert "ADR1_TRACEBACK=1" in err
    monkeypatch.setenv("ADR1_TRACEBACK", "1")
    with pytest.raises(KeyError):
        main(["compare", "a", "b"])


def interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def test_ctrl_c_says_interrupted_and_how_to_resume(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(adr1.world.cli, "generate", interrupt)
    code, err = run(["generate", "--logs", "1", "--out", str(tmp_path / "g")], capsys)
    assert (code, err) == (130, "adr1 generate: interrupted; rerun the same command to resume")
    monkeypatch.setattr(adr1.compare.cli, "compare_files", interrupt)
    assert run(["compare", "a", "b"], capsys) == (130, "adr1 compare: interrupted")
    assert set(RESUMABLE) <= set(subcommands())


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["generate", "--log", "2", "--out", "g"], "unrecognized argument --log (did you mean '--logs'"),
        (["generate", "--logs=2", "--out", "g", "--work", "1"], "unrecognized argument --work (did you mean '--workers'?)"),
        (["generat"], "invalid choice: 'generat' (did you mean 'generate'?)"),
        (["generate", "--logs", "1", "--out", "g", "--preset", "tin"], "invalid choice: 'tin' (did you mean 'tiny'?)"),
        (["generate", "--logs", "1", "--out", "g", "--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
        (["generate", "--logs", "1", "--out", "g", "--workers", "-4"], "argument --workers: must be an integer >= 1, got -4"),
        (["generate", "--logs", "0", "--out", "g"], "argument --logs: must be an integer >= 1, got 0"),
        (["generate", "--logs", "two", "--out", "g"], "argument --logs: expected an integer, got 'two'"),
        (["train-tokenizer", "--data", "d", "--out", "o", "--validation-frames", "-5"], "--validation-frames: must be an integer >= 0"),
        (["synthesize", "--data", "d", "--out", "o", "--train-clips", "-1"], "argument --train-clips: must be an integer >= 0, got -1"),
        (["evaluate", "--planner", "expert", "--data", "d", "--out", "o", "--batch-size", "0"], "--batch-size: must be an integer >= 1"),
        (["refine", "--policy", "p", "--world-model", "w", "--data", "d", "--out", "o", "--threads", "0"], "argument --threads: must be"),
        (["show", "x.npz", "--out", "x.png", "--fps", "0"], "argument --fps: must be a finite number > 0, got 0"),
        (["import-occ3d", "--root", "r", "--out", "o", "--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
    ],
)
def test_usage_errors_are_one_line_with_exit_2(argv, message, capsys):
    code, err = run(argv, capsys)
    prog = "adr1" if argv == ["generat"] else f"adr1 {argv[0]}"
    assert code == 2 and err.startswith(f"{prog}: error: ") and message in err and err.endswith(f"(see {prog} --help)"), err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train-tokenizer", "--data", "d", "--out", "o", "--steps", "0"], "--steps must be at least 1, got 0"),
        (["train-world-model", "--data", "d", "--tokenizer", "t", "--out", "o", "--seed", "-1"], "--seed must be >= 0, got -1"),
        (["synthesize", "--data", "d", "--out", "o", "--train-clips", "0", "--rfb-clips", "0"], "both 0: nothing to synthesise"),
        (["synthesize", "--data", "d", "--out", "o", "--min-boundary-spacing", "-1"], "--min-boundary-spacing must be > 0 m"),
        (["generate", "--logs", "1", "--out", "o", "--duration", "nan"], "--duration must be at least 6 s"),
        (["refine", "--policy", "p", "--world-model", "w", "--data", "d", "--out", "o", "--group", "1"], "--group must be an integer >= 2"),
    ],
)
def test_settings_out_of_range_name_their_flag(argv, message, capsys):
    code, err = run(argv, capsys)
    assert code == 2 and err.startswith(f"adr1 {argv[0]}: error: ") and message in err, err


def test_names_get_a_did_you_mean():
    assert did_you_mean("copy-lst", ["copy-last", "oracle"]) == " (did you mean 'copy-last'?)"
    assert did_you_mean("zebra", ["copy-last", "oracle"]) == ""
    with pytest.raises(FileNotFoundError, match=r"did you mean 'copy-last'\?"):
        load_world_model("copy-lst")
    with pytest.raises(ValueError, match=r"unknown planner 'rule-basd' \(did you mean 'rule-based'\?\)"):
        planner_by_name("rule-basd")
    with pytest.raises(ValueError, match=r"did you mean 'tiny'\?"):
        tokenizer_preset("tiyn")


def test_help_has_no_sphinx_markup_and_shows_defaults():
    for name, parser in subcommands().items():
        text = parser.format_help()
        assert ":class:" not in text and ":func:" not in text and "``" not in text, name
    show = " ".join(subcommands()["show"].format_help().split())
    assert "PATH is a clip .npz written by adr1.data.clip_io.save_clip" in show
    assert "GIF frames per second (default: 2.0)" in show
    synthesize = " ".join(subcommands()["synthesize"].format_help().split())
    assert "source splits of the RFB (default: val test)" in synthesize
    assert "(default: 0.4 0.3 0.3)" in synthesize
    assert "--workers N worker processes (default: all cores)" in " ".join(subcommands()["generate"].format_help().split())


def test_check_out_outside(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    link = tmp_path / "link"
    link.symlink_to(data)
    assert check_out_outside(tmp_path / "out", data=data) == (tmp_path / "out").resolve()
    assert check_out_outside(tmp_path, data=data) == tmp_path.resolve()  # an input inside --out is fine
    assert check_out_outside(data, world_model="oracle", data=None) == data.resolve()  # names and absent inputs are skipped
    with pytest.raises(OutputPathError, match=r"--out .* is the --data input; writing there would overwrite it"):
        check_out_outside(link, data=data)
    with pytest.raises(OutputPathError, match=r"--out .*sub lies inside the --world-model input"):
        check_out_outside(data / "sub", data=tmp_path, world_model=data)  # the innermost input is named
    with pytest.raises(OutputPathError, match=r"is the --data input"):
        check_out_outside(data, world_model=tmp_path, data=data)  # being an input beats lying inside one
    with pytest.raises(OutputPathError, match=r"--gallery .* is the A input"):
        check_out_outside(data, "--gallery", A=link)


def test_out_never_overwrites_an_input(tmp_path, capsys):
    model, other = tmp_path / "model", tmp_path / "other"
    model.mkdir()
    other.mkdir()
    (model / "config.json").write_text('{"kind": "forecaster"}')
    before = sorted(p.name for p in model.iterdir())
    code, err = run(["rfb", "--world-model", str(model), "--data", str(other), "--out", str(model)], capsys)
    assert code == 2
    assert err == f"adr1 rfb: error: --out {model} is the --world-model input; writing there would overwrite it: choose another --out"
    assert sorted(p.name for p in model.iterdir()) == before and (model / "config.json").read_text() == '{"kind": "forecaster"}'
    for argv, flag in (
        (["train-tokenizer", "--data", str(model), "--out", str(model)], "--data"),
        (["train-world-model", "--data", str(other), "--tokenizer", str(model), "--out", str(model / "wm")], "--tokenizer"),
        (["refine", "--policy", str(model), "--world-model", "oracle", "--data", str(other), "--out", str(model)], "--policy"),
        (["evaluate", "--planner", "rule-based", "--data", str(model), "--out", str(model)], "--data"),
        (["pretrain-policy", "--planner", "ego-mlp", "--data", str(model), "--out", str(model / "p")], "--data"),
        (["export-occ3d", "--data", str(model), "--out", str(model)], "--data"),
        (["import-occ3d", "--root", str(model), "--out", str(model / "i")], "--root"),
        (["synthesize", "--data", str(model / "train"), "--out", str(model)], "--data"),
        (["show", str(model), "--out", str(model / "x.png")], "PATH"),
        (["compare", str(model / "config.json"), str(other), "--out", str(model / "config.json")], "A"),
    ):
        (model / "train").mkdir(exist_ok=True)
        code, err = run(argv, capsys)
        assert code == 2 and err.startswith(f"adr1 {argv[0]}: error: --") and f"the {flag} input" in err, (argv, err)
        assert sorted(p.name for p in model.iterdir()) == [*before, "train"], argv


PROBES = {
    "show": lambda d: ["show", d, "--out", "x.png"],
    "evaluate --trajectories": lambda d: ["evaluate", "--trajectories", d, "--data", d, "--out", "e"],
    "rfb": lambda d: ["rfb", "--world-model", "copy-last", "--data", d, "--out", "r"],
    "evaluate": lambda d: ["evaluate", "--planner", "rule-based", "--data", d, "--out", "e"],
    "curate": lambda d: ["curate", "--data", d],
    "pretrain-policy": lambda d: ["pretrain-policy", "--planner", "ego-mlp", "--data", d, "--out", "p"],
    "synthesize": lambda d: ["synthesize", "--data", d, "--out", "s"],
    "import-occ3d": lambda d: ["import-occ3d", "--root", d, "--out", "i"],
    "export-occ3d": lambda d: ["export-occ3d", "--data", d, "--out", "x"],
    "train-tokenizer": lambda d: ["train-tokenizer", "--data", d, "--out", "t"],
    "train-world-model": lambda d: ["train-world-model", "--data", d, "--tokenizer", d, "--out", "w", "--no-counterfactual"],
    "refine": lambda d: ["refine", "--policy", d, "--world-model", "copy-last", "--data", d, "--out", "f"],
    "compare": lambda d: ["compare", d, d],
}


@pytest.mark.parametrize("kind", ["missing", "empty folder", "text file", "truncated npz"])
def test_every_subcommand_refuses_a_bad_input_in_one_line(kind, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = Path({"missing": "nothing-here", "empty folder": "empty", "text file": "notes.txt", "truncated npz": "cut.npz"}[kind])
    if kind == "empty folder":
        path.mkdir()
    elif kind == "text file":
        path.write_text("not data")
    elif kind == "truncated npz":
        np.savez(path, trajectories=np.zeros((100, 8, 3)))
        path.write_bytes(path.read_bytes()[:300])
    assert {name.split()[0] for name in PROBES} | {"generate", "demo"} == set(subcommands())  # generate and demo read no input
    for name, argv in PROBES.items():
        code, err = run(argv(str(path)), capsys)
        assert code == 2 and err.startswith(f"adr1 {name.split()[0]}: error: ") and str(path) in err, (name, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ([path.name] if path.exists() else [])


def test_a_demo_config_file_that_is_not_json_is_one_line(tmp_path, capsys):
    path = tmp_path / "demo.json"
    path.write_text(json.dumps({"logs": 0}))
    code, err = run(["demo", "--out", str(tmp_path / "run"), "--config", str(path)], capsys)
    assert code == 2 and err == f"adr1 demo: error: {path}: DemoConfig.logs must be at least 1, got 0"


def test_a_warning_is_one_line_without_its_source(tmp_path, monkeypatch, capsys):
    def warn_then_stop(*args, **kwargs):
        warnings.warn("tok/quality.json: the ego is\nnot measured", UserWarning, stacklevel=1)
        raise KeyboardInterrupt

    monkeypatch.setattr(adr1.world.cli, "generate", warn_then_stop)
    assert main(["generate", "--logs", "1", "--out", str(tmp_path / "g")]) == 130
    assert capsys.readouterr().err.splitlines() == [
        "adr1 generate: warning: tok/quality.json: the ego is not measured",
        "adr1 generate: interrupted; rerun the same command to resume",
    ]


def test_a_single_process_command_refuses_to_run_under_torchrun(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    code, err = run(["generate", "--logs", "1", "--out", str(tmp_path / "d")], capsys)
    assert code == 2 and "one of 2 torchrun processes" in err and "refine, train-tokenizer, train-world-model" in err
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    ("state", "field"),
    [
        ({"seed": 0, "config": {}}, "'stages'"),
        ({"seed": 0, "config": {}, "stages": ["rfb"]}, "'stages'"),
        ({"seed": 0, "stages": {}}, "'config'"),
    ],
)
def test_a_damaged_demo_json_is_one_line_naming_its_field(state, field, tmp_path, capsys):
    (tmp_path / "demo.json").write_text(json.dumps(state))
    code, err = run(["demo", "--minimal", "--out", str(tmp_path)], capsys)
    assert code == 2 and f"{tmp_path / 'demo.json'}: field {field}" in err


def test_a_checkpoint_of_another_kind_is_named(tmp_path):
    folder = tmp_path / "tok"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"tokenizer": "scene-tokenizer", "format": 1, "step": 0, "files": {}}))
    with pytest.raises(Adr1Error, match=r"a tokenizer checkpoint \(scene-tokenizer\), not a planner checkpoint"):
        planner_by_name(str(folder))


@pytest.mark.parametrize("flag", ["--eps-m", "--gate-m"])
def test_import_distances_must_be_positive(flag, tmp_path, capsys):
    code, err = run(["import-occ3d", "--root", str(tmp_path), "--out", str(tmp_path / "o"), flag, "-1"], capsys)
    assert code == 2 and f"{flag} must be a finite distance > 0" in err


def test_running_out_of_gpu_memory_is_one_line_not_a_bug(monkeypatch, capsys):
    import torch

    def oom(*args, **kwargs):
        raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB. GPU 0 has a total capacity of 8 GiB")

    monkeypatch.setattr(adr1.compare.cli, "compare_files", oom)
    code, err = run(["compare", "a", "b"], capsys)
    assert code == 1
    assert err == "adr1 compare: error: out of GPU memory (CUDA out of memory); try a smaller batch or another --device"
