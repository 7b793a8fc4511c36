"""Clips as scene tokens: what the forecaster trains on.

The tokenizer is frozen while the forecaster trains, so every frame of every training clip is
encoded once: :func:`tokenize_store` gives a :class:`TokenTable` of code indices
``int16[N, T, h, w]`` of every frame in the model's frame convention (``"ego"``: frame k in the
ego frame at the clip's pose k, the counterfactual trajectory's for a counterfactual clip, which
is the paper's warp of the logged world; ``"anchor"``: as stored), the codes ``int16[N, F, h, w]``
of each future frame's motion-compensated prior (:mod:`adr1.world_model.priors`, under the clip's
own future poses) and ego poses ``float32[N, T, 3]`` (anchor frame, rear axle, m and rad), and
caches it as ``tokens-<key>.npz`` in a folder of the caller's choice. The key hashes the
tokenizer's weights, the store's manifest, the split and the frame, so a stale cache is never read.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from adr1.data.clip import Clip
from adr1.data.frames import FrameWindow
from adr1.data.store import DatasetStore
from adr1.io.atomic import atomic_write_bytes
from adr1.io.npz import ClipFileError, NpzReader, npz_bytes
from adr1.occupancy.frames import check_frame
from adr1.world_model.priors import motion_compensated_last
from adr1.world_model.protocol import History
from adr1.world_model.tokenizer import SceneTokenizer

CACHE_FORMAT = "frames+prior-1"
"""Part of the cache key: the layout of a token table (a cache of another layout is never read)."""


@dataclass(frozen=True)
class TokenTable:
    """``ids`` str[N] clip ids, ``tokens`` int16[N, T, h, w] code indices of every frame, ``prior`` int16[N, F, h, w] codes of each
    future frame's prior, ``poses`` float32[N, T, 3] ego poses (anchor frame)."""

    ids: np.ndarray
    tokens: np.ndarray
    prior: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return int(self.tokens.shape[0])


def cache_key(tokenizer: SceneTokenizer, store: DatasetStore, split: str | None, frame: str) -> str:
    """Hex digest of the tokenizer's tensors, the store's manifest file, the split, the frame and :data:`CACHE_FORMAT`."""
    digest = hashlib.sha256()
    for name, tensor in sorted(tokenizer.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    digest.update((Path(store.root) / "manifest.jsonl").read_bytes())
    digest.update(f"{split}|{frame}|{CACHE_FORMAT}".encode())
    return digest.hexdigest()[:20]


CACHE_MAX_BYTES = 1 << 40
"""A token cache is as large as its dataset's token tables; only the consistency of each field's header and zip member is checked."""


def _read_cache(path: Path) -> TokenTable:
    try:
        with NpzReader(path, max_bytes=CACHE_MAX_BYTES) as f:
            return TokenTable(ids=f.get("ids"), tokens=f.get("tokens"), prior=f.get("prior"), poses=f.get("poses"))
    except ClipFileError as err:
        raise ClipFileError(f"token cache: {err}; delete the file to rebuild it") from None


def clip_frames(clip: Clip, frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(semantics, ego)`` uint8/bool[T, X, Y, Z] of every frame of ``clip`` and of its F future priors ([F, X, Y, Z]), in ``frame``."""
    window = FrameWindow.of_clip(clip, 0, clip.num_frames).in_frame(check_frame(frame, f"clip {clip.id!r}"))
    history = History.from_clip(clip, frame)
    prior = motion_compensated_last(history, np.asarray(clip.ego_poses[clip.history :], dtype=np.float64)[None])
    return window.semantics, window.ego, prior.semantics[0], prior.ego[0]


@torch.no_grad()
def tokenize_store(
    tokenizer: SceneTokenizer,
    store: DatasetStore,
    split: str | None,
    cache_dir: str | os.PathLike[str],
    frame: str = "ego",
    batch_frames: int = 32,
    progress: bool = True,
) -> TokenTable:
    """The token table of ``store``'s clips in ``split`` (``None``: all) in convention ``frame``, read from or written to ``cache_dir``.

    The tokenizer's grid must be the store's. Every clip must have the same number of frames.
    """
    tokenizer.config.grid.require_same(store.grid, f"tokenizer against store {store.root}")
    entries = store.entries(split=split)
    if not entries:
        raise ValueError(f"store {store.root}: no clips" + (f" in split {split!r}" if split else "") + " to tokenize")
    path = Path(cache_dir) / f"tokens-{cache_key(tokenizer, store, split, frame)}.npz"
    if path.is_file():
        return _read_cache(path)
    was_training = tokenizer.training
    tokenizer.eval()
    tokens: list[np.ndarray] = []
    priors, poses, ids = [], [], []
    for entry in tqdm(entries, desc=f"tokenize {Path(store.root).name}", unit="clip", disable=not progress):
        clip = store.load_clip(entry["id"])
        if tokens and clip.num_frames != tokens[0].shape[0]:
            raise ValueError(f"store {store.root}: clip {clip.id!r} has {clip.num_frames} frames, the first has {tokens[0].shape[0]}")
        semantics, ego, prior_semantics, prior_ego = clip_frames(clip, frame)
        codes = tokenizer.codes(np.concatenate([semantics, prior_semantics]), np.concatenate([ego, prior_ego]), batch_frames)
        codes_np = codes.cpu().numpy().astype(np.int16)
        tokens.append(codes_np[: clip.num_frames])
        priors.append(codes_np[clip.num_frames :])
        poses.append(np.asarray(clip.ego_poses, dtype=np.float32))
        ids.append(clip.id)
    tokenizer.train(was_training)
    table = TokenTable(ids=np.asarray(ids), tokens=np.stack(tokens), prior=np.stack(priors), poses=np.stack(poses))
    atomic_write_bytes(path, npz_bytes({"ids": table.ids, "tokens": table.tokens, "prior": table.prior, "poses": table.poses}))
    return table
