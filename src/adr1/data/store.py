"""A dataset on disk: a folder of clip / scenario ``.npz`` files with a manifest.

Layout of a store folder::

    dataset.json      {"schema_version", "name", "grid": GridSpec.to_dict(), "config", "summary"}
    manifest.jsonl    one JSON object per stored item, appended as items are added
    clips/<id>.npz    clip files          (adr1.data.clip_io format)
    scenarios/<id>.npz scenario files

A manifest line holds ``id``, ``split`` (train / val / test), ``source``, ``failure``
(none / offroad / static / dynamic), ``file`` (path relative to the store), ``sha256`` (of
the file), ``kind`` (clip / scenario), ``tags`` and any extra keys given to :meth:`add`
(for example ``log``).

Crash safety: an item's file is written atomically *before* its manifest line, and the line
is appended with one write followed by flush and fsync. An item is stored once its line is
complete, so a run interrupted at any point resumes by adding the same items again: the
ones in the manifest are skipped, an orphaned file is simply rewritten, and a partial final
manifest line (a crash mid-append) is dropped with a warning when the store is opened.
``dataset.json`` is only ever replaced atomically. One process writes to a store at a time.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

from adr1.data.clip import FAILURE_TYPES, Clip, Scenario
from adr1.data.clip_io import load_clip, load_scenario, save_clip, save_scenario
from adr1.errors import Adr1Error
from adr1.io.atomic import atomic_write_bytes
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

PathLike = str | os.PathLike[str]


class StoreError(Adr1Error, ValueError):
    """A dataset store is missing, malformed or used inconsistently; the message names the file."""


def _json_bytes(obj: Any, where: str) -> bytes:
    try:
        return (json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")
    except (TypeError, ValueError) as err:
        raise StoreError(f"{where}: not JSON-serialisable: {err}") from None


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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
    return entry


def write_item(root: PathLike, grid: GridSpec, item: Clip | Scenario, split: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Validate ``item`` and write its file atomically under store folder ``root``.

    Returns the manifest entry to pass to :meth:`DatasetStore.commit`. Safe to call from
    several processes at once for different ids.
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
    entry["sha256"] = save_scenario(root / relative, item) if isinstance(item, Scenario) else save_clip(root / relative, item)
    return entry


class DatasetStore:
    """A dataset folder of clips and scenarios; build with :meth:`create` or :meth:`open`."""

    def __init__(self, root: Path, info: dict[str, Any], entries: list[dict[str, Any]], manifest_size: int) -> None:
        """Internal: use :meth:`create` or :meth:`open`.

        ``manifest_size`` is the byte length of the complete manifest lines; anything after
        it (a partial line) is cut off before the next append.
        """
        self.root = root
        self._info = info
        self.grid = GridSpec.from_dict(info["grid"])
        self._entries = entries
        self._index = {e["id"]: i for i, e in enumerate(entries)}
        self._manifest_size = manifest_size

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def create(cls, root: PathLike, grid: GridSpec, name: str, config: dict[str, Any] | None = None) -> DatasetStore:
        """Create a store at ``root``, or reopen the one already there to resume adding to it.

        An existing store must have the same grid (else :class:`GridMismatchError`); if its
        name or config differ, a warning says so and the stored ones are kept. A non-empty
        folder that is not a store is refused (:class:`StoreError`).
        """
        root = Path(root)
        if (root / DATASET_FILE).is_file():
            store = cls.open(root)
            store.grid.require_same(grid, f"store {root} ({DATASET_FILE})")
            if store.name != name or store.config != json.loads(_json_bytes(config or {}, f"store {root}: config")):
                warnings.warn(f"store {root}: reopened with a different name or config; keeping the stored ones", stacklevel=2)
            return store
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise StoreError(f"{root}: exists and is not an empty folder or a dataset store (no {DATASET_FILE}); refusing to write there")
        info = {"schema_version": STORE_SCHEMA_VERSION, "name": name, "grid": grid.to_dict(), "config": config or {}, "summary": {}}
        data = _json_bytes(info, f"store {root}: config")
        root.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(root / MANIFEST_FILE, b"")
        atomic_write_bytes(root / DATASET_FILE, data)
        return cls.open(root)

    @classmethod
    def open(cls, root: PathLike) -> DatasetStore:
        """Open an existing store; errors name the file (and manifest line) that is wrong."""
        root = Path(root)
        info_path, manifest_path = root / DATASET_FILE, root / MANIFEST_FILE
        if not info_path.is_file():
            raise FileNotFoundError(2, f"not a dataset store (no {DATASET_FILE})", str(root))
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
        if not manifest_path.is_file():
            raise FileNotFoundError(2, "dataset store has no manifest", str(manifest_path))
        entries, good_size = cls._read_manifest(manifest_path)
        return cls(root, info, entries, good_size)

    @staticmethod
    def _read_manifest(path: Path) -> tuple[list[dict[str, Any]], int]:
        """Parsed manifest lines and the byte length they span (a partial last line excluded)."""
        data = path.read_bytes()
        good_size = data.rfind(b"\n") + 1
        if good_size < len(data):
            line = data.count(b"\n") + 1
            warnings.warn(
                f"{path}: dropping a partial last line (line {line}, {len(data) - good_size} bytes)"
                " left by an interrupted write; that item will be rewritten when it is added again",
                stacklevel=3,
            )
        entries: list[dict[str, Any]] = []
        seen: dict[str, int] = {}
        for number, raw in enumerate(data[:good_size].split(b"\n")[:-1], start=1):
            where = f"{path} line {number}"
            if not raw.strip():
                continue
            entry = parse_json(raw, where, StoreError)
            _check_entry(entry, where)
            if entry["id"] in seen:
                raise StoreError(f"{where}: id {entry['id']!r} already listed on line {seen[entry['id']]}")
            seen[entry["id"]] = number
            entries.append(entry)
        return entries, good_size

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
        return self.commit(write_item(self.root, self.grid, item, split, extra))

    def commit(self, entry: dict[str, Any]) -> dict[str, Any]:
        """Append the manifest line of an item whose file :func:`write_item` already wrote.

        This lets worker processes write files in parallel while one process owns the
        manifest. An id already stored is left as it is.
        """
        if self.has(entry["id"]):
            return dict(self._entries[self._index[entry["id"]]])
        _check_entry(entry, f"store {self.root}: entry for {entry.get('id')!r}")
        self._append(entry)
        return dict(entry)

    def _append(self, entry: dict[str, Any]) -> None:
        """Append one manifest line (one write, flush, fsync), cutting off any partial last line first."""
        line = (json.dumps(entry, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")
        path = self.root / MANIFEST_FILE
        with open(path, "r+b") as f:
            f.truncate(self._manifest_size)
            f.seek(self._manifest_size)
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self._manifest_size += len(line)
        self._index[entry["id"]] = len(self._entries)
        self._entries.append(entry)

    def path_of(self, item_id: str) -> Path:
        """The file of a stored item."""
        if not self.has(item_id):
            raise StoreError(f"store {self.root} has no item {item_id!r}")
        return self.root / self._entries[self._index[item_id]]["file"]

    def load(self, item_id: str) -> Clip | Scenario:
        """Load a stored item (a :class:`Clip` or :class:`Scenario`, by its kind), checking its grid."""
        path = self.path_of(item_id)
        if self._entries[self._index[item_id]]["kind"] == "scenario":
            scenario = load_scenario(path)
            self.grid.require_same(scenario.clip.grid, f"file {path}")
            return scenario
        return self.load_clip(item_id)

    def load_scenario(self, item_id: str) -> Scenario:
        """Load a stored :class:`Scenario` (grid checked); a :class:`StoreError` if the item is a bare clip."""
        item = self.load(item_id)
        if not isinstance(item, Scenario):
            raise StoreError(f"store {self.root}: item {item_id!r} is a clip, not a scenario (no map, futures or expert)")
        return item

    def load_clip(self, item_id: str) -> Clip:
        """The clip of a stored item (for a scenario only its clip, without map and futures), grid checked."""
        path = self.path_of(item_id)
        clip = load_clip(path)
        self.grid.require_same(clip.grid, f"file {path}")
        return clip

    def verify(self) -> list[str]:
        """Recompute every file's sha256; returns one message per missing or altered file (empty if all is well)."""
        problems = []
        for entry in self._entries:
            path = self.root / entry["file"]
            if not path.is_file():
                problems.append(f"{entry['id']}: file {entry['file']} is missing")
            elif _sha256_file(path) != entry["sha256"]:
                problems.append(f"{entry['id']}: file {entry['file']} does not match its sha256 (altered or corrupt)")
        return problems
