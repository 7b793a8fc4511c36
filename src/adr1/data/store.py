"""A dataset on disk: a folder of clip / scenario ``.npz`` files with a manifest.

Layout of a store folder::

    dataset.json      {"schema_version", "name", "grid": GridSpec.to_dict(), "config", "summary"}
    manifest.jsonl    one JSON object per stored item, appended as items are added
    clips/<id>.npz    clip files          (adr1.data.clip_io format)
    scenarios/<id>.npz scenario files
    .writer.lock      the writer lock (empty; see :mod:`adr1.data.store_lock`)

A manifest line holds ``id``, ``split`` (train / val / test), ``source``, ``failure``
(none / offroad / static / dynamic), ``file`` (path relative to the store), ``sha256`` (of
the file), ``kind`` (clip / scenario), ``tags`` and any extra keys given to :meth:`add`
(for example ``log``).

Crash safety: an item's file is written atomically *before* its manifest line, and the line
is appended with one write followed by flush and fsync. An item is stored once its line is
complete, so a run interrupted at any point resumes by adding the same items again: the
ones in the manifest are skipped, an orphaned file is simply rewritten, and a partial final
manifest line (a crash mid-append) is cut off with a warning when a writer reopens the store
(a reader ignores it, with a warning). ``dataset.json`` is written last when a store is
created and only ever replaced atomically, so a folder without it holds at most the empty
manifest and temporary files of a creation that was cut short, and is taken over again.

One writer per store: :meth:`DatasetStore.create` and ``open(writable=True)`` take the
store's writer lock, and a second process is refused. Nothing in the manifest is trusted:
a ``file`` must be a relative path inside the store (no ``..``, no absolute path, no
symbolic link on the way), and every load checks the file's sha256 against the manifest.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import stat
import warnings
import weakref
from collections import Counter
from pathlib import Path
from types import TracebackType
from typing import Any

from adr1.data.clip import FAILURE_TYPES, Clip, Scenario
from adr1.data.clip_io import load_clip, load_scenario, save_clip, save_scenario
from adr1.data.store_lock import LOCK_FILE, WriterLock
from adr1.errors import Adr1Error
from adr1.io.atomic import atomic_write_bytes, remove_leftover_temps, temp_target
from adr1.io.json_file import parse_json, read_json_object
from adr1.occupancy.grid import GridMismatchError, GridSpec

STORE_SCHEMA_VERSION = 1
"""Version of the store layout (``dataset.json`` + ``manifest.jsonl``)."""
SPLITS: tuple[str, ...] = ("train", "val", "test")
KINDS: tuple[str, ...] = ("clip", "scenario")
DATASET_FILE = "dataset.json"
MANIFEST_FILE = "manifest.jsonl"
REQUIRED_ENTRY_KEYS: tuple[str, ...] = ("id", "split", "source", "failure", "file", "sha256", "kind")
_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,199}")
_PATH_PART = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,254}")
"""One component of a path inside a store: no empty, hidden, ``.`` or ``..`` part."""

PathLike = str | os.PathLike[str]


class StoreError(Adr1Error, ValueError):
    """A dataset store is missing, malformed or used inconsistently; the message names the file."""


def _json_bytes(obj: Any, where: str) -> bytes:
    try:
        return (json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")
    except (TypeError, ValueError) as err:
        raise StoreError(f"{where}: not JSON-serialisable: {err}") from None


def _open_regular(path: Path, flags: int = os.O_RDONLY) -> int:
    """A descriptor of the regular file ``path``, refusing a symbolic link or anything but a plain file."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise StoreError(f"{path}: is a symbolic link; a dataset store's files must be its own (copy the file instead)") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise StoreError(f"{path}: is not a regular file")
    return fd


def _read_regular(path: Path) -> bytes:
    with os.fdopen(_open_regular(path), "rb") as f:
        return f.read()


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with os.fdopen(_open_regular(path), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_relative_path(relative: Any, where: str) -> str:
    """``relative`` if it is a path inside a store: ``/``-separated names, not absolute, no ``..``, ``.``, hidden or empty part."""
    if not isinstance(relative, str) or not all(_PATH_PART.fullmatch(part) for part in relative.split("/")):
        raise StoreError(
            f"{where}: {relative!r} is not a path inside the store"
            " (a relative, '/'-separated path of plain names: no '..', no absolute path)"
        )
    return relative


def confined_path(root: Path, relative: Any, where: str) -> Path:
    """The path of ``relative`` inside store folder ``root``, refused if it leaves the store or passes a symbolic link.

    The file need not exist yet (the check also guards writes).
    """
    path = root / check_relative_path(relative, where)
    if os.path.realpath(path) != os.path.join(os.path.realpath(root), *relative.split("/")):
        raise StoreError(
            f"{where}: {path} passes through a symbolic link; a dataset store's files must be its own (no links out of the store)"
        )
    return path


def _check_entry(entry: Any, where: str) -> dict[str, Any]:
    if not isinstance(entry, dict):
        raise StoreError(f"{where}: expected a JSON object, got {type(entry).__name__}")
    missing = [k for k in REQUIRED_ENTRY_KEYS if k not in entry]
    if missing:
        raise StoreError(f"{where}: missing keys {missing}")
    for key in REQUIRED_ENTRY_KEYS:
        if not isinstance(entry[key], str):
            raise StoreError(f"{where}: key {key!r} must be a string, got {entry[key]!r}")
    for key, allowed in (("split", SPLITS), ("failure", FAILURE_TYPES), ("kind", KINDS)):
        if entry[key] not in allowed:
            raise StoreError(f"{where}: key {key!r} must be one of {allowed}, got {entry[key]!r}")
    if not _ID_PATTERN.fullmatch(entry["id"]):
        raise StoreError(f"{where}: id {entry['id']!r} is not a valid item id")
    check_relative_path(entry["file"], f"{where}: key 'file'")
    return entry


def write_item(root: PathLike, grid: GridSpec, item: Clip | Scenario, split: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Validate ``item`` and write its file atomically under store folder ``root``.

    Returns the manifest entry to pass to :meth:`DatasetStore.commit`. Safe to call from
    several processes at once for different ids (the process that commits holds the lock).
    """
    root = Path(root)
    clip = item.clip if isinstance(item, Scenario) else item
    if not isinstance(clip, Clip):
        raise TypeError(f"store {root}: can only add a Clip or a Scenario, got {type(item).__name__}")
    if split not in SPLITS:
        raise ValueError(f"store {root}: unknown split {split!r}; choose one of {SPLITS}")
    if not isinstance(clip.id, str) or not _ID_PATTERN.fullmatch(clip.id):
        raise ValueError(
            f"store {root}: clip id {clip.id!r} is not usable as a file name"
            " (letters, digits, '.', '_', '-'; starting with a letter or digit; at most 200 characters)"
        )
    if not isinstance(clip.grid, GridSpec):
        raise GridMismatchError(f"store {root}: clip {clip.id!r} has no GridSpec grid")
    grid.require_same(clip.grid, f"store {root}: clip {clip.id!r}")
    kind = "scenario" if isinstance(item, Scenario) else "clip"
    extra = dict(extra or {})
    clash = sorted(set(extra) & {*REQUIRED_ENTRY_KEYS, "tags"})
    if clash:
        raise ValueError(f"store {root}: extra keys {clash} are reserved manifest keys")
    relative = f"{kind}s/{clip.id}.npz"
    entry = {
        "id": clip.id,
        "split": split,
        "source": clip.source,
        "failure": clip.failure_type,
        "file": relative,
        "sha256": "",
        "kind": kind,
        "tags": list(clip.tags),
        **extra,
    }
    _json_bytes(entry, f"store {root}: manifest entry for {clip.id!r}")
    path = confined_path(root, relative, f"store {root}: clip {clip.id!r}")
    entry["sha256"] = save_scenario(path, item) if isinstance(item, Scenario) else save_clip(path, item)
    return entry


class DatasetStore:
    """A dataset folder of clips and scenarios; build with :meth:`create` or :meth:`open`.

    A store opened for writing holds the store's writer lock until :meth:`close`, the end of a
    ``with`` block, its garbage collection or the end of the process, whichever comes first.
    """

    def __init__(
        self, root: Path, info: dict[str, Any], entries: list[dict[str, Any]], manifest_size: int, lock: WriterLock | None
    ) -> None:
        """Internal: use :meth:`create` or :meth:`open`.

        ``manifest_size`` is the byte length of the complete manifest lines; ``lock`` is the
        writer lock of a store opened for writing (``None``: read only).
        """
        self.root = root
        self._info = info
        self.grid = GridSpec.from_dict(info["grid"])
        self._entries = entries
        self._index = {e["id"]: i for i, e in enumerate(entries)}
        self._manifest_size = manifest_size
        self._lock = lock
        self._release = weakref.finalize(self, lock.release) if lock is not None else None

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def create(cls, root: PathLike, grid: GridSpec, name: str, config: dict[str, Any] | None = None) -> DatasetStore:
        """Create a store at ``root`` and open it for writing, or reopen the one already there to resume adding to it.

        An existing store must have the same grid (else :class:`GridMismatchError`); if its
        name or config differ, a warning says so and the stored ones are kept. A non-empty
        folder that is not a store is refused (:class:`StoreError`); one that holds only what
        an interrupted creation leaves (an empty manifest, temporary files) is taken over.
        Another process writing to the store raises :class:`~adr1.data.store_lock.StoreBusyError`.
        """
        root = Path(root)
        info = {"schema_version": STORE_SCHEMA_VERSION, "name": name, "grid": grid.to_dict(), "config": config or {}, "summary": {}}
        data = _json_bytes(info, f"store {root}: config")
        if not (root / DATASET_FILE).is_file():
            cls._require_unused(root)
            root.mkdir(parents=True, exist_ok=True)
            lock = WriterLock(root)
            try:
                if not (root / DATASET_FILE).is_file():  # not created by another process meanwhile
                    cls._require_unused(root)
                    cls._remove_temporaries(root)
                    atomic_write_bytes(root / MANIFEST_FILE, b"")
                    atomic_write_bytes(root / DATASET_FILE, data)
                return cls._open_to_write(root, grid, info)
            finally:
                lock.release()
        return cls._open_to_write(root, grid, info)

    @classmethod
    def _open_to_write(cls, root: Path, grid: GridSpec, info: dict[str, Any]) -> DatasetStore:
        """The store at ``root`` opened for writing, its grid checked against ``grid`` and its name and config compared with ``info``'s."""
        store = cls.open(root, writable=True)
        try:
            store.grid.require_same(grid, f"store {root} ({DATASET_FILE})")
        except BaseException:
            store.close()
            raise
        if store.name != info["name"] or store.config != json.loads(_json_bytes(info["config"], f"store {root}: config")):
            warnings.warn(f"store {root}: reopened with a different name or config; keeping the stored ones", stacklevel=3)
        return store

    @staticmethod
    def _require_unused(root: Path) -> None:
        """Refuse ``root`` unless it is absent, empty, or holds only what an interrupted creation leaves."""
        if not root.exists():
            return
        foreign = None if root.is_dir() else root
        if foreign is None:
            for path in root.iterdir():
                ours = path.name == LOCK_FILE or temp_target(path.name) in (DATASET_FILE, MANIFEST_FILE)
                empty_manifest = path.name == MANIFEST_FILE and not path.is_symlink() and path.is_file() and path.stat().st_size == 0
                if not (ours or empty_manifest):
                    foreign = path
                    break
        if foreign is not None:
            raise StoreError(
                f"{root}: exists and is not an empty folder or a dataset store (no {DATASET_FILE}; it holds {foreign.name});"
                " refusing to write there"
            )

    @staticmethod
    def _remove_temporaries(root: Path) -> None:
        """Remove the temporary files of writes that a killed run left (the caller holds the writer lock)."""
        for path in root.iterdir():
            if temp_target(path.name) in (DATASET_FILE, MANIFEST_FILE):
                path.unlink()
            elif path.is_dir() and not path.is_symlink():
                remove_leftover_temps(path)

    @classmethod
    def open(cls, root: PathLike, writable: bool = False) -> DatasetStore:
        """Open an existing store; errors name the file (and manifest line) that is wrong.

        ``writable`` takes the writer lock (:class:`~adr1.data.store_lock.StoreBusyError` if
        another process holds it), cuts off a partial last manifest line and removes temporary
        files left by a killed run; a store opened without it can only be read.
        """
        root = Path(root)
        if not (root / DATASET_FILE).is_file():
            raise FileNotFoundError(2, f"not a dataset store (no {DATASET_FILE})", str(root))
        lock = WriterLock(root) if writable else None
        try:
            info = cls._read_info(root)
            manifest_path = root / MANIFEST_FILE
            if not manifest_path.is_file():
                raise FileNotFoundError(2, "dataset store has no manifest", str(manifest_path))
            if lock is not None:
                cls._remove_temporaries(root)
            entries, good_size = cls._read_manifest(manifest_path, repair=lock is not None)
        except BaseException:
            if lock is not None:
                lock.release()
            raise
        return cls(root, info, entries, good_size, lock)

    @staticmethod
    def _read_info(root: Path) -> dict[str, Any]:
        info_path = root / DATASET_FILE
        if info_path.is_symlink():
            raise StoreError(f"{info_path}: is a symbolic link; a dataset store's files must be its own (copy the file instead)")
        info = read_json_object(info_path, StoreError, f"not a dataset store (no {DATASET_FILE})")
        if info.get("schema_version") != STORE_SCHEMA_VERSION:
            raise StoreError(f"{info_path}: unknown schema_version {info.get('schema_version')!r} (this adr1 reads {STORE_SCHEMA_VERSION})")
        for key in ("name", "grid", "config", "summary"):
            if key not in info:
                raise StoreError(f"{info_path}: missing key {key!r}")
        try:
            GridSpec.from_dict(info["grid"])
        except (ValueError, TypeError) as err:
            raise StoreError(f"{info_path}: key 'grid' is not a grid spec: {err}") from None
        return info

    @staticmethod
    def _read_manifest(path: Path, repair: bool = False) -> tuple[list[dict[str, Any]], int]:
        """Parsed manifest lines and the byte length they span (a partial last line excluded).

        With ``repair`` (a writer), a partial last line is cut off the file; a reader leaves it.
        """
        data = _read_regular(path)
        good_size = data.rfind(b"\n") + 1
        if good_size < len(data):
            line = data.count(b"\n") + 1
            what = f"{path}: dropping a partial last line (line {line}, {len(data) - good_size} bytes"
            what += ", NUL bytes)" if data[good_size:].strip(b"\0") == b"" else ")"
            if repair:
                with os.fdopen(_open_regular(path, os.O_RDWR), "r+b") as f:
                    f.truncate(good_size)
                    os.fsync(f.fileno())
                warnings.warn(f"{what} left by an interrupted write: cut off; that item is written again when it is added", stacklevel=3)
            else:
                warnings.warn(
                    f"{what} left by an interrupted write (or by a writer still at work);"
                    " rerunning the command that wrote the store repairs it",
                    stacklevel=3,
                )
        entries: list[dict[str, Any]] = []
        seen: dict[str, int] = {}
        for number, raw in enumerate(data[:good_size].split(b"\n")[:-1], start=1):
            where = f"{path} line {number}"
            if not raw.strip():
                continue
            if b"\0" in raw:
                raise StoreError(
                    f"{where}: holds {raw.count(0)} NUL bytes (two processes appended at once, without the writer lock);"
                    " the lines from here on cannot be trusted"
                )
            entry = parse_json(raw, where, StoreError)
            _check_entry(entry, where)
            if entry["id"] in seen:
                raise StoreError(f"{where}: id {entry['id']!r} already listed on line {seen[entry['id']]}")
            seen[entry["id"]] = number
            entries.append(entry)
        return entries, good_size

    @property
    def writable(self) -> bool:
        """Whether this store was opened for writing (and holds the writer lock)."""
        return self._lock is not None

    def close(self) -> None:
        """Release the writer lock (a no-op for a read-only store); the store can still be read."""
        if self._release is not None:
            self._release()
        self._lock = self._release = None

    def __enter__(self) -> DatasetStore:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def _require_writable(self) -> None:
        if self._lock is None:
            raise StoreError(
                f"store {self.root}: opened read-only (or closed); open it with DatasetStore.create or open(writable=True) to write"
            )

    # -- metadata -----------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """The dataset's name."""
        return self._info["name"]

    @property
    def config(self) -> dict[str, Any]:
        """The configuration the dataset was created with (a copy)."""
        return json.loads(json.dumps(self._info["config"]))

    @property
    def summary(self) -> dict[str, Any]:
        """The free-form summary in ``dataset.json`` (a copy)."""
        return json.loads(json.dumps(self._info["summary"]))

    def update_summary(self, values: dict[str, Any]) -> None:
        """Merge ``values`` into the summary and replace ``dataset.json`` atomically."""
        self._require_writable()
        info = dict(self._info, summary={**self._info["summary"], **values})
        atomic_write_bytes(self.root / DATASET_FILE, _json_bytes(info, f"{self.root / DATASET_FILE}: summary"))
        self._info = info

    # -- items ----------------------------------------------------------------------------------

    def has(self, item_id: str) -> bool:
        """Whether an item with this id is stored (its manifest line is complete)."""
        return item_id in self._index

    def entries(self, split: str | None = None, failure: str | None = None) -> list[dict[str, Any]]:
        """Manifest entries (copies) in the order added, optionally filtered by split and failure type."""
        if split is not None and split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of {SPLITS}")
        if failure is not None and failure not in FAILURE_TYPES:
            raise ValueError(f"unknown failure type {failure!r}; choose one of {FAILURE_TYPES}")
        return [dict(e) for e in self._entries if (split is None or e["split"] == split) and (failure is None or e["failure"] == failure)]

    def splits(self) -> dict[str, int]:
        """Number of items per split (every split listed, zeros included)."""
        counts = Counter(e["split"] for e in self._entries)
        return {s: counts.get(s, 0) for s in SPLITS}

    def add(self, item: Clip | Scenario, split: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Store ``item`` in ``split`` and return its manifest entry.

        If the id is already stored nothing is written and the existing entry is returned, so
        a resumed run can add everything again. The item is validated and must be on the
        store's grid (:class:`GridMismatchError`). ``extra`` adds JSON keys to the manifest
        line (not the reserved ones).
        """
        clip = item.clip if isinstance(item, Scenario) else item
        if isinstance(clip, Clip) and self.has(clip.id):
            return dict(self._entries[self._index[clip.id]])
        self._require_writable()
        return self.commit(write_item(self.root, self.grid, item, split, extra))

    def commit(self, entry: dict[str, Any]) -> dict[str, Any]:
        """Append the manifest line of an item whose file :func:`write_item` already wrote.

        This lets worker processes write files in parallel while one process owns the
        manifest. An id already stored is left as it is.
        """
        if self.has(entry["id"]):
            return dict(self._entries[self._index[entry["id"]]])
        self._require_writable()
        _check_entry(entry, f"store {self.root}: entry for {entry.get('id')!r}")
        self._append(entry)
        return dict(entry)

    def _append(self, entry: dict[str, Any]) -> None:
        """Append one manifest line (one write, flush, fsync) at the end of the lines this store knows.

        A partial line after them (this process's own write cut short) is cut off first;
        complete lines this store does not know mean another writer: refused.
        """
        line = (json.dumps(entry, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")
        path = self.root / MANIFEST_FILE
        with os.fdopen(_open_regular(path, os.O_RDWR), "r+b") as f:
            size = os.fstat(f.fileno()).st_size
            f.seek(self._manifest_size)
            if size < self._manifest_size or b"\n" in f.read():
                raise StoreError(
                    f"{path}: changed since this store was opened ({size} bytes, {self._manifest_size} expected);"
                    " another writer was at work: reopen the store"
                )
            f.truncate(self._manifest_size)
            f.seek(self._manifest_size)
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self._manifest_size += len(line)
        self._index[entry["id"]] = len(self._entries)
        self._entries.append(entry)

    def _entry(self, item_id: str) -> dict[str, Any]:
        if not self.has(item_id):
            raise StoreError(f"store {self.root} has no item {item_id!r}")
        return self._entries[self._index[item_id]]

    def path_of(self, item_id: str) -> Path:
        """The file of a stored item (checked to lie inside the store, not checked against its sha256)."""
        return confined_path(self.root, self._entry(item_id)["file"], f"{self.root / MANIFEST_FILE}: item {item_id!r} key 'file'")

    def file_path(self, relative: Any, where: str) -> Path:
        """The path of another file a manifest line names (``relative`` to the store), confined like :meth:`path_of`."""
        return confined_path(self.root, relative, where)

    def _checked_path(self, item_id: str) -> Path:
        """The file of a stored item, its sha256 checked against the manifest."""
        path = self.path_of(item_id)
        try:
            digest = _sha256_file(path)
        except FileNotFoundError:
            raise FileNotFoundError(errno.ENOENT, f"listed in {self.root / MANIFEST_FILE} but missing", str(path)) from None
        if digest != self._entry(item_id)["sha256"]:
            raise StoreError(f"file {path}: does not match its sha256 in {self.root / MANIFEST_FILE} (altered or corrupt)")
        return path

    def _check_loaded(self, clip: Clip, item_id: str, path: Path) -> None:
        if clip.id != item_id:
            raise StoreError(f"file {path}: holds clip {clip.id!r}, but {self.root / MANIFEST_FILE} lists it as {item_id!r}")
        self.grid.require_same(clip.grid, f"file {path}")

    def load(self, item_id: str) -> Clip | Scenario:
        """Load a stored item (a :class:`Clip` or :class:`Scenario`, by its kind), checking its sha256, id and grid."""
        if self._entry(item_id)["kind"] == "scenario":
            path = self._checked_path(item_id)
            scenario = load_scenario(path)
            self._check_loaded(scenario.clip, item_id, path)
            return scenario
        return self.load_clip(item_id)

    def load_scenario(self, item_id: str) -> Scenario:
        """Load a stored :class:`Scenario` (checked as in :meth:`load`); a :class:`StoreError` if the item is a bare clip."""
        item = self.load(item_id)
        if not isinstance(item, Scenario):
            raise StoreError(f"store {self.root}: item {item_id!r} is a clip, not a scenario (no map, futures or expert)")
        return item

    def load_clip(self, item_id: str) -> Clip:
        """The clip of a stored item (for a scenario only its clip, without map and futures), checked as in :meth:`load`."""
        path = self._checked_path(item_id)
        clip = load_clip(path)
        self._check_loaded(clip, item_id, path)
        return clip

    def verify(self) -> list[str]:
        """Recompute every file's sha256; returns one message per missing, altered or unconfined file (empty if all is well)."""
        problems = []
        for entry in self._entries:
            try:
                path = self.path_of(entry["id"])
            except StoreError as err:
                problems.append(f"{entry['id']}: {err}")
                continue
            if not path.is_file():
                problems.append(f"{entry['id']}: file {entry['file']} is missing")
                continue
            try:
                altered = _sha256_file(path) != entry["sha256"]
            except StoreError as err:
                problems.append(f"{entry['id']}: {err}")
                continue
            if altered:
                problems.append(f"{entry['id']}: file {entry['file']} does not match its sha256 (altered or corrupt)")
        return problems


def open_store(store_or_path: DatasetStore | PathLike) -> DatasetStore:
    """The store itself, or the one opened (read-only) at the path."""
    return store_or_path if isinstance(store_or_path, DatasetStore) else DatasetStore.open(store_or_path)
