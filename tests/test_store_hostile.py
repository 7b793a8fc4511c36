"""Dataset stores under crashes, concurrent writers and hostile manifests.

Kill points are simulated deterministically: an exception raised from ``os.replace`` (the
commit point of every atomic write) or from the manifest append at the N-th call, and one
real ``SIGKILL``. A resumed run must give the same bytes as an uninterrupted one (every file
of the store but its lock). A hostile or damaged store must fail with one line naming the
file, exit 2 from the CLI, no traceback, and nothing written.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import adr1
import adr1.io.atomic
import adr1.world.generate as generate_module
from adr1.cli import main
from adr1.counterfactual import synthesize
from adr1.data import DatasetStore, StoreError
from adr1.data.parallel import WorkerDiedError, ordered_map
from adr1.data.store_lock import LOCK_FILE, StoreBusyError
from adr1.occ3d.reader import ImportConfig, import_occ3d
from adr1.world.generate import generate
from adr1.world.simulate import WorldConfig
from helpers.data_clips import GRID, make_clip
from helpers.occ3d import occ3d_root, straight_poses

FAST = WorldConfig(duration=8.0)
RUN = {"preset": "tiny", "logs": 1, "seed": 8, "workers": 1, "config": FAST, "progress": False}
_REAL_ONE_LOG = generate_module._one_log


class Crash(BaseException):
    """Stands for the process being killed at that point (not an Exception: nothing may catch it)."""


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file() and p.name != LOCK_FILE}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    root = tmp_path_factory.mktemp("uninterrupted") / "ds"
    generate(root, **RUN)
    return _snapshot(root)


@pytest.fixture
def no_hang() -> Iterator[None]:
    """Fail a test that would otherwise wait forever."""

    def _hung(signum: int, frame: object) -> None:
        raise TimeoutError("hung for 120 s")

    previous = signal.signal(signal.SIGALRM, _hung)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def _crash_replace_at(monkeypatch: pytest.MonkeyPatch, n: int) -> list[int]:
    """Make the ``n``-th atomic rename (0-based) raise :class:`Crash`; returns the call counter."""
    real, calls = os.replace, [0]

    def replace(src: str, dst: str) -> None:
        calls[0] += 1
        if calls[0] - 1 == n:
            raise Crash(dst)
        real(src, dst)

    monkeypatch.setattr(adr1.io.atomic.os, "replace", replace)
    return calls


def _error_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"adr1 {command}: error: ") and "Traceback" not in err, err
    return lines[0]


# -- resume gives the same bytes at every kill point --------------------------------------------


# One 1-log run renames: manifest.jsonl and dataset.json (creation), three window files, dataset.json (summary).
@pytest.mark.parametrize("kill_at", range(6))
def test_generate_killed_at_any_rename_resumes_to_the_same_bytes(
    kill_at: int, uninterrupted: dict[str, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "ds"
    with monkeypatch.context() as patch:
        calls = _crash_replace_at(patch, kill_at)
        with pytest.raises(Crash):
            generate(root, **RUN)
    assert calls[0] == kill_at + 1
    (root / f".dataset.json.{kill_at:x<8}.tmp").write_bytes(b"{")  # what a real kill leaves behind
    generate(root, **RUN)
    assert _snapshot(root) == uninterrupted


@pytest.mark.parametrize("kill_at", [0, 2])
def test_generate_killed_mid_append_resumes_to_the_same_bytes(
    kill_at: int, uninterrupted: dict[str, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "ds"
    real, calls = DatasetStore._append, [0]

    def torn_append(self: DatasetStore, entry: dict) -> None:
        calls[0] += 1
        if calls[0] - 1 == kill_at:
            with open(self.root / "manifest.jsonl", "ab") as f:
                f.write(json.dumps(entry).encode()[:40])  # half a line, then the process dies
            raise Crash()
        real(self, entry)

    with monkeypatch.context() as patch:
        patch.setattr(DatasetStore, "_append", torn_append)
        with pytest.raises(Crash):
            generate(root, **RUN)
    with pytest.warns(UserWarning, match=r"manifest\.jsonl: dropping a partial last line .* cut off"):
        generate(root, **RUN)
    assert _snapshot(root) == uninterrupted


@pytest.mark.parametrize("kill_at", [3, 4])
def test_synthesize_killed_between_a_failure_and_its_safe_source_resumes_to_the_same_bytes(
    kill_at: int, tiny_dataset: DatasetStore, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An RFB pool of one clip renames: manifest, dataset.json, the failure clip, its safe source clip, dataset.json."""
    run = {"train_clips": 0, "rfb_clips": 1, "seed": 3, "progress": False}
    synthesize(tiny_dataset.root, tmp_path / "full", **run)
    with monkeypatch.context() as patch:
        calls = _crash_replace_at(patch, kill_at)
        with pytest.raises(Crash):
            synthesize(tiny_dataset.root, tmp_path / "part", **run)
    assert calls[0] == kill_at + 1
    synthesize(tiny_dataset.root, tmp_path / "part", **run)
    assert _snapshot(tmp_path / "part") == _snapshot(tmp_path / "full")
    assert {e["role"] for e in DatasetStore.open(tmp_path / "part" / "rfb").entries()} == {"failure", "safe"}


def test_import_killed_between_a_visibility_file_and_its_clip_resumes_to_the_same_bytes(
    tmp_path: Path, occ3d_sample: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0001": (straight_poses(10), "train")}, occ3d_sample)
    config = ImportConfig(preset="tiny")
    import_occ3d(root, tmp_path / "full", config, workers=1, progress=False)
    with monkeypatch.context() as patch:
        calls = _crash_replace_at(patch, 3)  # manifest, dataset.json, the one window's visibility file, its clip file
        with pytest.raises(Crash):
            import_occ3d(root, tmp_path / "part", config, workers=1, progress=False)
    assert calls[0] == 4
    summary = import_occ3d(root, tmp_path / "part", config, workers=1, progress=False)
    assert summary["new_clips"] == summary["clips"] == 1
    assert _snapshot(tmp_path / "part") == _snapshot(tmp_path / "full")


def test_a_real_sigkill_before_dataset_json_is_renamed_is_recovered(uninterrupted: dict[str, bytes], tmp_path: Path) -> None:
    root = tmp_path / "ds"
    script = textwrap.dedent(
        f"""
        import os, signal
        import adr1.io.atomic
        from adr1.world.generate import generate
        from adr1.world.simulate import WorldConfig
        real = os.replace
        def replace(src, dst):
            if str(dst).endswith("dataset.json"):
                os.kill(os.getpid(), signal.SIGKILL)
            real(src, dst)
        adr1.io.atomic.os.replace = replace
        generate({str(root)!r}, "tiny", logs=1, seed=8, workers=1, config=WorldConfig(duration=8.0), progress=False)
        """
    )
    src = str(Path(adr1.__file__).parents[1])
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""), OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, timeout=120, check=False)
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()
    assert not (root / "dataset.json").exists() and any(p.name.startswith(".dataset.json.") for p in root.iterdir())
    generate(root, **RUN)  # once refused forever ("exists and is not an empty folder or a dataset store")
    assert _snapshot(root) == uninterrupted
    assert not list(root.rglob("*.tmp"))


def test_a_folder_holding_anything_else_is_still_refused(tmp_path: Path) -> None:
    (tmp_path / "manifest.jsonl").write_text('{"id": "x"}\n')  # not what a cut-short creation leaves
    with pytest.raises(StoreError, match=r"not an empty folder or a dataset store .*holds manifest\.jsonl"):
        DatasetStore.create(tmp_path, GRID, "unit")
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_nul_tail_is_reported_to_a_reader_and_repaired_by_the_writer(uninterrupted: dict[str, bytes], tmp_path: Path) -> None:
    root = tmp_path / "ds"
    generate(root, **RUN)
    manifest = root / "manifest.jsonl"
    with open(manifest, "ab") as f:
        f.write(b"\0" * 9525)
    with pytest.warns(UserWarning, match=r"partial last line \(line 4, 9525 bytes, NUL bytes\).*rerunning the command"):
        assert len(DatasetStore.open(root).entries()) == 3
    assert manifest.stat().st_size > 9525  # a reader changes nothing
    with pytest.warns(UserWarning, match="cut off"):
        generate(root, **RUN)
    assert _snapshot(root) == uninterrupted


def test_nul_bytes_inside_the_manifest_are_named(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _two_clip_store(root)
    manifest = root / "manifest.jsonl"
    first, second = manifest.read_bytes().splitlines(keepends=True)
    manifest.write_bytes(first + b"\0" * 9525 + second)  # what two unlocked writers left
    with pytest.raises(StoreError, match=r"manifest\.jsonl line 2: holds 9525 NUL bytes"):
        DatasetStore.open(root)


# -- a dead worker fails the run ---------------------------------------------------------------


def _die_on_two(job: int) -> int:
    if job == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return job * 10


def _fail_on_two(job: int) -> int:
    if job == 2:
        raise ValueError("job 2: bad input")
    return job


def _die_on_second_log(job: tuple) -> dict:
    if job[2].endswith("log00001"):
        os.kill(os.getpid(), signal.SIGKILL)
    return _REAL_ONE_LOG(job)


def test_a_killed_worker_fails_the_map_instead_of_hanging(no_hang: None) -> None:
    with pytest.raises(WorkerDiedError, match=r"a worker process died .* rerun the same command to resume"):
        list(ordered_map(_die_on_two, range(6), workers=2))
    assert list(ordered_map(_die_on_two, [0, 1, 3], workers=2)) == [0, 10, 30]
    with pytest.raises(ValueError, match=r"^job 2: bad input$"):  # a worker's own error comes through as it is
        list(ordered_map(_fail_on_two, range(6), workers=2))


def test_generate_with_a_killed_worker_exits_2_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], no_hang: None
) -> None:
    monkeypatch.setattr(generate_module, "_one_log", _die_on_second_log)
    out = tmp_path / "ds"
    argv = ["generate", "--out", str(out), "--preset", "tiny", "--logs", "2", "--seed", "8", "--workers", "2", "--duration", "8", "--quiet"]
    assert main(argv) == 2
    assert "a worker process died" in _error_line(capsys, "generate")
    assert DatasetStore.open(out).verify() == []


# -- one writer per store ----------------------------------------------------------------------


def _hold_writer(root: str, ready: mp.synchronize.Event) -> None:  # type: ignore[name-defined]
    store = DatasetStore.open(root, writable=True)
    ready.set()
    signal.pause()
    store.close()


@pytest.fixture
def held(tmp_path: Path) -> Iterator[callable]:
    """``held(root)`` holds the store at ``root`` open for writing in another process until the test ends (then SIGKILL)."""
    procs = []

    def hold(root: Path) -> mp.Process:
        ctx = mp.get_context("fork")
        ready = ctx.Event()
        proc = ctx.Process(target=_hold_writer, args=(str(root), ready), daemon=True)
        proc.start()
        assert ready.wait(60), "the holder did not open the store"
        procs.append(proc)
        return proc

    yield hold
    for proc in procs:
        proc.kill()
        proc.join()


def test_a_second_writer_process_is_refused_until_the_first_dies(tmp_path: Path, held) -> None:
    root = tmp_path / "ds"
    DatasetStore.create(root, GRID, "unit").close()
    holder = held(root)
    with pytest.raises(StoreBusyError, match=rf"{root}: another process is writing to this dataset store .*\.writer\.lock"):
        DatasetStore.create(root, GRID, "unit")
    with pytest.raises(StoreBusyError):
        DatasetStore.open(root, writable=True)
    assert DatasetStore.open(root).entries() == []  # readers are not locked out
    holder.kill()  # kill -9: the OS releases the lock
    holder.join()
    with DatasetStore.create(root, GRID, "unit") as store:
        store.add(make_clip("a"), "train")
    assert DatasetStore.open(root).has("a")


def test_a_second_generate_on_a_busy_store_exits_2_and_writes_nothing(tmp_path: Path, held, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "ds"
    generate(root, **RUN)
    before = _snapshot(root)
    held(root)
    argv = [
        "generate",
        "--out",
        str(root),
        "--preset",
        "tiny",
        "--logs",
        "2",
        "--seed",
        "8",
        "--workers",
        "1",
        "--duration",
        "8",
        "--quiet",
    ]
    assert main(argv) == 2
    assert "another process is writing to this dataset store" in _error_line(capsys, "generate")
    assert _snapshot(root) == before


def test_a_second_synthesize_on_one_out_exits_2_and_writes_nothing(
    tiny_dataset: DatasetStore, tmp_path: Path, held, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cf"
    DatasetStore.create(out / "train", tiny_dataset.grid, "counterfactual-train").close()
    before = _snapshot(out)
    held(out / "train")
    argv = ["synthesize", "--data", str(tiny_dataset.root), "--out", str(out), "--train-clips", "1", "--rfb-clips", "0", "--quiet"]
    assert main(argv) == 2
    assert f"{out / 'train'}: another process is writing" in _error_line(capsys, "synthesize")
    assert _snapshot(out) == before


def test_an_in_process_writer_that_fell_behind_is_refused(tmp_path: Path) -> None:
    first = DatasetStore.create(tmp_path / "ds", GRID, "unit")
    second = DatasetStore.create(tmp_path / "ds", GRID, "unit")  # the same process: shares the lock
    second.add(make_clip("a"), "train")
    with pytest.raises(StoreError, match=r"manifest\.jsonl: changed since this store was opened"):
        first.add(make_clip("b"), "train")
    assert [e["id"] for e in DatasetStore.open(tmp_path / "ds").entries()] == ["a"]


def test_a_read_only_store_refuses_to_write(tmp_path: Path) -> None:
    DatasetStore.create(tmp_path / "ds", GRID, "unit").close()
    store = DatasetStore.open(tmp_path / "ds")
    with pytest.raises(StoreError, match="opened read-only"):
        store.add(make_clip("a"), "train")
    with pytest.raises(StoreError, match="opened read-only"):
        store.update_summary({"x": 1})
    assert not (tmp_path / "ds" / "clips").exists()


# -- the manifest is not trusted ---------------------------------------------------------------


def _two_clip_store(root: Path) -> DatasetStore:
    with DatasetStore.create(root, GRID, "unit") as store:
        store.add(make_clip("a"), "train")
        store.add(make_clip("b"), "train")
    return DatasetStore.open(root)


def _rewrite_entry(root: Path, item_id: str, **changes: str) -> None:
    manifest = root / "manifest.jsonl"
    lines = [json.loads(line) for line in manifest.read_text().splitlines()]
    manifest.write_text("".join(json.dumps(e | changes if e["id"] == item_id else e) + "\n" for e in lines))


@pytest.mark.parametrize(
    "file", ["../../etc/passwd", "/proc/self/environ", "../other-store/clips/a.npz", "clips/../../x.npz", "clips//a.npz", ""]
)
def test_a_manifest_path_out_of_the_store_is_refused_on_open(tmp_path: Path, file: str) -> None:
    root = tmp_path / "ds"
    _two_clip_store(root)
    _rewrite_entry(root, "a", file=file)
    with pytest.raises(StoreError, match=rf"manifest\.jsonl line 1: key 'file': {file!r} is not a path inside the store"):
        DatasetStore.open(root)


def test_show_refuses_a_manifest_path_to_another_store(tiny_dataset: DatasetStore, tmp_path: Path, capsys) -> None:
    root, other = tmp_path / "ds", tmp_path / "other-store"
    shutil.copytree(tiny_dataset.root, root)
    shutil.copytree(tiny_dataset.root, other)
    first, second = tiny_dataset.entries()[:2]
    _rewrite_entry(root, first["id"], file=f"../other-store/{second['file']}", sha256=second["sha256"])
    assert main(["show", str(root), "--id", first["id"], "--out", str(tmp_path / "x.png")]) == 2
    assert "'../other-store/" in _error_line(capsys, "show") and not (tmp_path / "x.png").exists()


def test_symbolic_links_in_a_store_are_refused(tmp_path: Path) -> None:
    root, outside = tmp_path / "ds", tmp_path / "outside"
    store = _two_clip_store(root)
    outside.mkdir()
    shutil.copy(root / "clips/a.npz", outside / "a.npz")
    (root / "clips/a.npz").unlink()
    (root / "clips/a.npz").symlink_to(outside / "a.npz")  # same bytes, same sha256: still not the store's own
    with pytest.raises(StoreError, match=r"clips/a\.npz passes through a symbolic link"):
        store.load_clip("a")
    assert any("symbolic link" in p for p in store.verify())
    shutil.move(root / "clips", outside / "clips")
    (root / "clips").symlink_to(outside / "clips")
    with pytest.raises(StoreError, match=r"clips/b\.npz passes through a symbolic link"):
        store.load_clip("b")
    with pytest.raises(StoreError, match="symbolic link"), DatasetStore.create(root, GRID, "unit") as writer:
        writer.add(make_clip("c"), "train")  # would be written through the link, out of the store
    assert not (outside / "clips/c.npz").exists()


def test_a_symlinked_manifest_is_refused_and_its_target_untouched(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _two_clip_store(root)
    target = tmp_path / "elsewhere.jsonl"
    shutil.move(root / "manifest.jsonl", target)
    (root / "manifest.jsonl").symlink_to(target)
    before = target.read_bytes()
    for opener in (lambda: DatasetStore.open(root), lambda: DatasetStore.create(root, GRID, "unit")):
        with pytest.raises(StoreError, match=r"manifest\.jsonl: is a symbolic link"):
            opener()
    assert target.read_bytes() == before
    (root / "manifest.jsonl").unlink()
    shutil.move(target, root / "manifest.jsonl")
    shutil.move(root / "dataset.json", tmp_path / "info.json")
    (root / "dataset.json").symlink_to(tmp_path / "info.json")
    with pytest.raises(StoreError, match=r"dataset\.json: is a symbolic link"):
        DatasetStore.open(root)


def test_a_fifo_in_place_of_a_clip_is_refused_without_blocking(tmp_path: Path, no_hang: None) -> None:
    root = tmp_path / "ds"
    store = _two_clip_store(root)
    (root / "clips/a.npz").unlink()
    os.mkfifo(root / "clips/a.npz")
    with pytest.raises(StoreError, match=r"clips/a\.npz: is not a regular file"):
        store.load_clip("a")


# -- checksums are verified on every load ------------------------------------------------------


def test_every_load_checks_the_sha256_and_the_id(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    store = _two_clip_store(root)
    path = root / "clips/a.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    for load in (store.load, store.load_clip):
        with pytest.raises(StoreError, match=r"clips/a\.npz: does not match its sha256 in .*manifest\.jsonl"):
            load("a")
    shutil.copy(root / "clips/b.npz", path)  # another clip's file with its sha256: the wrong clip
    _rewrite_entry(root, "a", sha256=DatasetStore.open(root).entries()[1]["sha256"])
    with pytest.raises(StoreError, match=r"clips/a\.npz: holds clip 'b', but .* lists it as 'a'"):
        DatasetStore.open(root).load("a")
    (root / "clips/b.npz").unlink()
    with pytest.raises(FileNotFoundError, match=r"listed in .*manifest\.jsonl but missing"):
        store.load("b")


def _tampered_copy(tiny_dataset: DatasetStore, root: Path, split: str) -> str:
    """A copy of the fixture whose every ``split`` item's sha256 in the manifest is wrong; returns one such id."""
    shutil.copytree(tiny_dataset.root, root)
    lines = [json.loads(line) for line in (root / "manifest.jsonl").read_text().splitlines()]
    for e in lines:
        if e["split"] == split:
            e["sha256"] = "0" * 64
    (root / "manifest.jsonl").write_text("".join(json.dumps(e) + "\n" for e in lines))
    return next(e["id"] for e in lines if e["split"] == split)


@pytest.mark.parametrize("command", ["show", "synthesize", "evaluate"])
def test_commands_refuse_a_file_that_does_not_match_its_sha256(
    command: str, tiny_dataset: DatasetStore, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, out = tmp_path / "ds", tmp_path / "out"
    split = {"show": "train", "synthesize": "train", "evaluate": "val"}[command]
    item = _tampered_copy(tiny_dataset, root, split)
    argv = {
        "show": ["show", str(root), "--id", item, "--out", str(tmp_path / "x.png")],
        "synthesize": ["synthesize", "--data", str(root), "--out", str(out), "--train-clips", "1", "--rfb-clips", "0", "--quiet"],
        "evaluate": ["evaluate", "--planner", "constant-velocity", "--data", str(root), "--out", str(out), "--split", "val", "--quiet"],
    }[command]
    assert main(argv) == 2
    assert "does not match its sha256" in _error_line(capsys, command)
    assert not (tmp_path / "x.png").exists() and not (out / "train" / "clips").exists()


def test_a_resumed_import_style_summary_counts_every_stored_item(tmp_path: Path) -> None:
    from adr1.data.store_summary import CLASS_COUNTS_KEY, current_frame_counts, stored_class_counts

    with DatasetStore.create(tmp_path / "ds", GRID, "unit") as store:
        a, b = make_clip("a"), make_clip("b")
        store.add(a, "train", {CLASS_COUNTS_KEY: current_frame_counts(a)})
        store.add(b, "train")  # an older store's line without the key: counted from the file
    expected = sum(np.bincount(c.semantics[c.history - 1].ravel(), minlength=18) for c in (a, b))
    np.testing.assert_array_equal(stored_class_counts(DatasetStore.open(tmp_path / "ds")), expected)
