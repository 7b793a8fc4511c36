"""Losses of the scene tokenizer and its codebook statistics.

Every voxel tensor indexes ``[B, x, y, z]`` of the anchor-frame grid (class logits put the
class axis second: ``[B, C, X, Y, Z]``). ``valid`` bool[B, X, Y, Z] marks the voxels a loss
may look at; invalid voxels contribute nothing, whatever their labels or logits.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from adr1.world_model.presets import TokenizerConfig
from adr1.world_model.tokenizer import voxel_memory_order

LOVASZ_MODES = ("sort", "histogram")
"""How :func:`lovasz_softmax` orders the errors: an exact sort, or a K-bin histogram (within 2/K of exact)."""
LOVASZ_BINS = 1024
"""K, the histogram's bins over the errors' range [0, 1]: the Lovász term is then within 2/1024 of the sorted one."""


def _log_probs(
    class_logits: torch.Tensor, labels: torch.Tensor, valid: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """``(log p float[B, C, V], labels int64[B, V], valid bool[B, V] or None)``: the class log-softmax and the
    voxels' labels and mask, the V = X*Y*Z voxels taken in the memory order of ``class_logits``.

    The decoder's logits are a permuted view (height is its slowest voxel axis); walking the voxels in
    memory order spares a transposing copy of the logits, and no loss here depends on the voxel order.
    """
    order = voxel_memory_order(class_logits)
    b, c = class_logits.shape[:2]
    log_p = F.log_softmax(class_logits.permute(0, 1, *order), dim=1).reshape(b, c, -1)
    spatial = [d - 1 for d in order]
    target = labels.permute(0, *spatial).reshape(b, -1).long()
    keep = None if valid is None else valid.permute(0, *spatial).reshape(b, -1).bool()
    return log_p, target, None if keep is None or bool(keep.all()) else keep


def _focal(
    log_p: torch.Tensor, target: torch.Tensor, keep: torch.Tensor | None, gamma: float, class_weights: torch.Tensor | None
) -> torch.Tensor:
    """:func:`focal_loss` of prepared :func:`_log_probs` output."""
    log_pt = log_p.gather(1, target[:, None]).squeeze(1)
    loss = -log_pt if gamma == 0 else -((1.0 - log_pt.exp()) ** gamma) * log_pt
    if keep is None and class_weights is None:
        return loss.mean()
    weight = torch.ones_like(loss) if class_weights is None else class_weights.to(loss.dtype)[target]
    if keep is not None:
        weight = weight * keep
    total = weight.sum()
    if not bool(total > 0):
        return log_p.sum() * 0.0
    return torch.where(weight > 0, weight * loss, 0.0).sum() / total


def focal_loss(
    class_logits: torch.Tensor,
    labels: torch.Tensor,
    valid: torch.Tensor | None = None,
    gamma: float = 2.0,
    class_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Mean over valid voxels of ``-w_y (1 - p_y)^gamma log p_y`` (Lin et al. 2017).

    ``class_logits`` float[B, C, X, Y, Z], ``labels`` int[B, X, Y, Z]; ``class_weights``
    float[C] or ``None``. ``gamma = 0`` is (weighted) cross-entropy. With class weights the mean
    divides by the summed weights of the valid voxels, as ``F.cross_entropy`` does.
    """
    return _focal(*_log_probs(class_logits, labels, valid), gamma, class_weights)


def lovasz_grad(sorted_foreground: torch.Tensor) -> torch.Tensor:
    """Gradient of the Lovász extension of the Jaccard loss at errors sorted in decreasing order.

    ``sorted_foreground`` float[..., P] (one row per class) is 1 where the voxel belongs to the
    class, in the order of decreasing error. Entry i is
    ``Δ(first i+1 voxels) - Δ(first i voxels)`` with ``Δ(M) = 1 - |gt \\ M| / |gt ∪ M|`` the
    Jaccard loss when the voxels ``M`` are mispredicted (Berman et al. 2018, Eq. 8-9).
    """
    gts = sorted_foreground.sum(-1, keepdim=True)
    intersection = gts - sorted_foreground.cumsum(-1)
    union = gts + (1.0 - sorted_foreground).cumsum(-1)
    jaccard = 1.0 - intersection / union
    return torch.cat([jaccard[..., :1], jaccard[..., 1:] - jaccard[..., :-1]], dim=-1)


def _histogram_weights(
    errors: torch.Tensor, foreground: torch.Tensor, keep: torch.Tensor | None, bins: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The Lovász weights of the errors float[B, P, V] (P present classes; overwritten) ordered by K = ``bins``
    bins instead of sorted: ``(signed float[B, P, V], offset float[])``, each voxel's weight with the sign
    of ``d error / d p`` (``-`` for the class's foreground, 0 for invalid voxels) and the sum of the
    foreground's weights, so that the summed weighted errors are ``(p * signed).sum() + offset``.

    With ``n_f``, ``n_b`` the class's foreground and background voxels in a bin, ``F``, ``B`` those in
    the bins of larger error and ``G`` all its foreground voxels, the bin's voxels take the Jaccard
    increments of the two extreme orders within the bin (all foreground first, or all background
    first), averaged: every foreground voxel ``(1/u0 + 1/u1) / 2`` and every background voxel
    ``(G - F - n_f/2) / (u0 u1)`` (together ``(G - F - n_f/2) (1/u0 - 1/u1)``), with
    ``u0 = G + B`` and ``u1 = u0 + n_b`` the union before and after the bin. Any order of the voxels
    that sorts the bins gives the exact Lovász value of the errors rounded down to their bin, which
    moves the value by at most 1/K, and weighing the unrounded errors by these increments by at most
    1/K more (the increments are non-negative and sum to at most 1): the result is within 2/K of
    the sorted Lovász-softmax.
    """
    p = errors.shape[1]
    # float arithmetic in place (exact: indices stay far below 2**24), one conversion at the end
    scaled = errors.mul_(bins).floor_().clamp_(max=bins - 1).mul_(2)
    scaled += torch.arange(0, 2 * p * bins, 2 * bins, dtype=scaled.dtype, device=scaled.device)[None, :, None]
    index = scaled.add_(foreground).long()
    if keep is not None:  # invalid voxels go to one more slot, of weight 0
        index.masked_fill_(~keep[:, None, :], 2 * p * bins)
    counts = torch.bincount(index.reshape(-1), minlength=2 * p * bins + 1)[: 2 * p * bins].double().reshape(p, bins, 2)
    n_b, n_f = counts[..., 0], counts[..., 1]
    total_b, total_f = n_b.cumsum(1), n_f.cumsum(1)
    g = total_f[:, -1:]
    above_b, above_f = total_b[:, -1:] - total_b, g - total_f
    u0 = g + above_b
    u1 = u0 + n_b
    w_b, w_f = (g - above_f - 0.5 * n_f) / (u0 * u1), 0.5 * (1.0 / u0 + 1.0 / u1)
    table = torch.cat([torch.stack([w_b, -w_f], dim=-1).reshape(-1), w_b.new_zeros(1)]).to(errors.dtype)
    return table[index], (n_f * w_f).sum().to(errors.dtype)


def _lovasz(log_p: torch.Tensor, target: torch.Tensor, keep: torch.Tensor | None, mode: str, bins: int) -> torch.Tensor:
    """:func:`lovasz_softmax` of prepared :func:`_log_probs` output."""
    if mode not in LOVASZ_MODES:
        raise ValueError(f"lovasz_softmax: mode must be one of {LOVASZ_MODES}, got {mode!r}")
    if bins < 1:
        raise ValueError(f"lovasz_softmax: bins must be positive, got {bins}")
    counts = torch.bincount(target.reshape(-1), weights=None if keep is None else keep.reshape(-1).float(), minlength=log_p.shape[1])
    present = torch.nonzero(counts > 0).squeeze(1)
    if present.numel() == 0:
        return log_p.sum() * 0.0
    probs = log_p.index_select(1, present).exp()
    foreground = target[:, None, :] == present[None, :, None]
    if keep is not None:
        foreground &= keep[:, None, :]
    if mode == "histogram":
        with torch.no_grad():
            signed, offset = _histogram_weights(torch.where(foreground, 1.0 - probs, probs), foreground, keep, bins)
        return ((probs * signed).sum() + offset) / present.numel()
    errors = torch.where(foreground, 1.0 - probs, probs)
    rows, fg_rows = errors.transpose(0, 1).reshape(present.numel(), -1), foreground.transpose(0, 1).reshape(present.numel(), -1)
    if keep is not None:
        flat = keep.reshape(-1)
        rows, fg_rows = rows[:, flat], fg_rows[:, flat]
    errors_sorted, order = rows.sort(dim=1, descending=True)
    return (errors_sorted * lovasz_grad(fg_rows.gather(1, order).to(rows.dtype))).sum(1).mean()


def lovasz_softmax(
    class_logits: torch.Tensor,
    labels: torch.Tensor,
    valid: torch.Tensor | None = None,
    mode: str = "histogram",
    bins: int = LOVASZ_BINS,
) -> torch.Tensor:
    """Lovász-softmax loss over all valid voxels of the batch (Berman, Rannen Triki & Blaschko,
    "The Lovász-Softmax loss: a tractable surrogate for the optimization of the
    intersection-over-union measure in neural networks", CVPR 2018, Eq. 12).

    For each class c present among the valid labels, the errors ``m_i = |1[y_i = c] - p_i(c)|``
    (softmax probabilities ``p``) are fed to the Lovász extension of the class's Jaccard loss:
    sorted in decreasing order, ``Σ_i m_(i) (Δ({1..i}) - Δ({1..i-1}))``. The loss is the mean over
    present classes ("present" in the paper's code); 0 when no voxel is valid.
    ``class_logits`` float[B, C, X, Y, Z], ``labels`` int[B, X, Y, Z].

    ``mode`` ``"sort"`` sorts the errors (exact); ``"histogram"`` orders them by ``bins`` = K bins
    of width 1/K instead of sorting (:func:`_histogram_weights`), within 2/K of exact and without
    the sort, which took 28 % of a tokenizer training step.
    """
    return _lovasz(*_log_probs(class_logits, labels, valid), mode, bins)


def ego_loss(ego_logits: torch.Tensor, ego: torch.Tensor, valid: torch.Tensor | None = None, pos_weight: float = 1.0) -> torch.Tensor:
    """Binary cross-entropy of ego logits float[B, X, Y, Z] against the ego body, mean over valid voxels.

    ``pos_weight`` multiplies the term of ego voxels: the ego is a few dozen of a frame's tens of
    thousands of voxels, and without it the decoder learns to leave the ego out.
    """
    weight = torch.tensor(float(pos_weight), dtype=ego_logits.dtype, device=ego_logits.device)
    loss = F.binary_cross_entropy_with_logits(ego_logits, ego.to(ego_logits.dtype), reduction="none", pos_weight=weight)
    if valid is None:
        return loss.mean()
    keep = valid.bool()
    return loss[keep].mean() if bool(keep.any()) else ego_logits.sum() * 0.0


def tokenizer_loss(
    class_logits: torch.Tensor,
    ego_logits: torch.Tensor,
    vq_loss: torch.Tensor,
    semantics: torch.Tensor,
    ego: torch.Tensor,
    valid: torch.Tensor | None,
    config: TokenizerConfig,
    lovasz: str = "histogram",
    lovasz_bins: int = LOVASZ_BINS,
) -> dict[str, torch.Tensor]:
    """The tokenizer's training loss and its parts: ``{"total", "class", "lovasz", "ego", "vq"}``.

    ``total = class + lovasz_weight * lovasz + ego_weight * ego + vq_weight * vq``, with ``class``
    the focal loss (``config.class_loss == "focal"``, ``config.focal_gamma``) or cross-entropy,
    both weighted by ``config.class_weights``. Shapes as in :func:`focal_loss` and :func:`ego_loss`.
    The class and Lovász terms share one log-softmax; ``lovasz`` and ``lovasz_bins`` are the
    ``mode`` and ``bins`` of :func:`lovasz_softmax`.
    """
    weights = None if config.class_weights is None else torch.tensor(config.class_weights, device=class_logits.device)
    gamma = config.focal_gamma if config.class_loss == "focal" else 0.0
    prepared = _log_probs(class_logits, semantics, valid)
    parts = {
        "class": _focal(*prepared, gamma, weights),
        "lovasz": _lovasz(*prepared, lovasz, lovasz_bins),
        "ego": ego_loss(ego_logits, ego, valid, config.ego_pos_weight),
        "vq": vq_loss.reshape(()),
    }
    parts["total"] = (
        parts["class"] + config.lovasz_weight * parts["lovasz"] + config.ego_weight * parts["ego"] + config.vq_weight * parts["vq"]
    )
    return parts


def codebook_usage(indices: torch.Tensor, codebook_size: int) -> tuple[float, float]:
    """``(fraction of the codebook used, perplexity)`` of the code indices int[...] (any shape).

    Perplexity is ``exp(H)`` of the empirical code distribution (natural log): 1 when one code
    is used, ``codebook_size`` when all are used equally. Negative indices (masked cells) are skipped.
    """
    flat = indices.reshape(-1).long()
    flat = flat[flat >= 0]
    if flat.numel() == 0:
        return 0.0, 0.0
    if int(flat.max()) >= codebook_size:
        raise ValueError(f"codebook_usage: index {int(flat.max())} is outside a codebook of {codebook_size}")
    counts = torch.bincount(flat, minlength=codebook_size).double()
    p = counts[counts > 0] / counts.sum()
    return float((counts > 0).sum()) / codebook_size, float(torch.exp(-(p * p.log()).sum()))
