"""Clips as scene tokens: what the forecaster trains on.

The tokenizer is frozen while the forecaster trains, so every frame of every training clip is
encoded once: :func:`tokenize_store` gives a :class:`TokenTable` of code indices
``int16[N, T, h, w]`` and ego poses ``float32[N, T, 3]`` (anchor frame, rear axle, m and rad)
and caches it as ``tokens-<key>.npz`` in a folder of the caller's choice. The key hashes the
tokenizer's weights, the store's manifest and the split, so a stale cache is never read.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from adr1.data.store import DatasetStore
from adr1.io.atomic import atomic_write_bytes
from adr1.io.npz import ClipFileError, NpzReader, npz_bytes
from adr1.world_model.tokenizer import SceneTokenizer


@dataclass(frozen=True)
class TokenTable:
    """``ids`` str[N] clip ids, ``tokens`` int16[N, T, h, w] code indices, ``poses`` float32[N, T, 3] ego poses."""

    ids: np.ndarray
    tokens: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return int(self.tokens.shape[0])


def cache_key(tokenizer: SceneTokenizer, store: DatasetStore, split: str | None) -> str:
    """Hex digest of the tokenizer's tensors, the store's manifest file and the split."""
    digest = hashlib.sha256()
    for name, tensor in sorted(tokenizer.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    digest.update((Path(store.root) / "manifest.jsonl").read_bytes())
    digest.update(str(split).encode())
    return digest.hexdigest()[:20]


CACHE_MAX_BYTES = 1 << 40
"""A token cache is as large as its dataset's token tables; only the consistency of each field's header and zip member is checked."""


def _read_cache(path: Path) -> TokenTable:
    try:
        with NpzReader(path, max_bytes=CACHE_MAX_BYTES) as f:
            return TokenTable(ids=f.get("ids"), tokens=f.get("tokens"), poses=f.get("poses"))
    except ClipFileError as err:
        raise ClipFileError(f"token cache: {err}; delete the file to rebuild it") from None


@torch.no_grad()
def tokenize_store(
    tokenizer: SceneTokenizer,
    store: DatasetStore,
    split: str | None,
    cache_dir: str | os.PathLike[str],
    batch_frames: int = 32,
    progress: bool = True,
) -> TokenTable:
    """The token table of ``store``'s clips in ``split`` (``None``: all), read from or written to ``cache_dir``.

    The tokenizer's grid must be the store's. Every clip must have the same number of frames.
    """
    tokenizer.config.grid.require_same(store.grid, f"tokenizer against store {store.root}")
    entries = store.entries(split=split)
    if not entries:
        raise ValueError(f"store {store.root}: no clips" + (f" in split {split!r}" if split else "") + " to tokenize")
    path = Path(cache_dir) / f"tokens-{cache_key(tokenizer, store, split)}.npz"
    if path.is_file():
        return _read_cache(path)
    was_training = tokenizer.training
    tokenizer.eval()
    device = next(tokenizer.parameters()).device
    tokens: list[np.ndarray] = []
    poses, ids = [], []
    for entry in tqdm(entries, desc=f"tokenize {Path(store.root).name}", unit="clip", disable=not progress):
        clip = store.load_clip(entry["id"])
        if tokens and clip.num_frames != tokens[0].shape[0]:
            raise ValueError(f"store {store.root}: clip {clip.id!r} has {clip.num_frames} frames, the first has {tokens[0].shape[0]}")
        semantics, ego = torch.from_numpy(clip.semantics).to(device), torch.from_numpy(clip.ego).to(device)
        codes = [tokenizer.encode(s, e)[1] for s, e in zip(semantics.split(batch_frames), ego.split(batch_frames))]
        tokens.append(torch.cat(codes).cpu().numpy().astype(np.int16))
        poses.append(np.asarray(clip.ego_poses, dtype=np.float32))
        ids.append(clip.id)
    tokenizer.train(was_training)
    table = TokenTable(ids=np.asarray(ids), tokens=np.stack(tokens), poses=np.stack(poses))
    atomic_write_bytes(path, npz_bytes({"ids": table.ids, "tokens": table.tokens, "poses": table.poses}))
    return table
