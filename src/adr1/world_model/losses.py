"""Losses of the scene tokenizer and its codebook statistics.

Every voxel tensor indexes ``[B, x, y, z]`` of the anchor-frame grid (class logits put the
class axis second: ``[B, C, X, Y, Z]``). ``valid`` bool[B, X, Y, Z] marks the voxels a loss
may look at; invalid voxels contribute nothing, whatever their labels or logits.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from adr1.world_model.presets import TokenizerConfig


def _valid_rows(class_logits: torch.Tensor, valid: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Logits as ``[N, C]`` rows, one per voxel, and the flat valid mask (``None`` = all)."""
    rows = class_logits.movedim(1, -1).reshape(-1, class_logits.shape[1])
    return rows, None if valid is None else valid.reshape(-1).bool()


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
    rows, keep = _valid_rows(class_logits, valid)
    target = labels.reshape(-1).long()
    if keep is not None:
        rows, target = rows[keep], target[keep]
    if target.numel() == 0:
        return class_logits.sum() * 0.0
    log_p = F.log_softmax(rows, dim=-1).gather(1, target[:, None]).squeeze(1)
    loss = -log_p if gamma == 0 else -((1.0 - log_p.exp()) ** gamma) * log_p
    if class_weights is None:
        return loss.mean()
    w = class_weights.to(loss.dtype)[target]
    return (w * loss).sum() / w.sum()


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


def lovasz_softmax(class_logits: torch.Tensor, labels: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Lovász-softmax loss over all valid voxels of the batch (Berman, Rannen Triki & Blaschko,
    "The Lovász-Softmax loss: a tractable surrogate for the optimization of the
    intersection-over-union measure in neural networks", CVPR 2018, Eq. 12).

    For each class c present among the valid labels, the errors ``m_i = |1[y_i = c] - p_i(c)|``
    (softmax probabilities ``p``) are fed to the Lovász extension of the class's Jaccard loss:
    sorted in decreasing order, ``Σ_i m_(i) (Δ({1..i}) - Δ({1..i-1}))``. The loss is the mean over
    present classes ("present" in the paper's code); 0 when no voxel is valid.
    ``class_logits`` float[B, C, X, Y, Z], ``labels`` int[B, X, Y, Z].
    """
    rows, keep = _valid_rows(class_logits, valid)
    target = labels.reshape(-1).long()
    if keep is not None:
        rows, target = rows[keep], target[keep]
    if target.numel() == 0:
        return class_logits.sum() * 0.0
    present = torch.unique(target)
    probs = rows.softmax(dim=-1).T[present]
    foreground = (target[None, :] == present[:, None]).to(probs.dtype)
    errors_sorted, order = (foreground - probs).abs().sort(dim=1, descending=True)
    return (errors_sorted * lovasz_grad(foreground.gather(1, order))).sum(1).mean()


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
) -> dict[str, torch.Tensor]:
    """The tokenizer's training loss and its parts: ``{"total", "class", "lovasz", "ego", "vq"}``.

    ``total = class + lovasz_weight * lovasz + ego_weight * ego + vq_weight * vq``, with ``class``
    the focal loss (``config.class_loss == "focal"``, ``config.focal_gamma``) or cross-entropy,
    both weighted by ``config.class_weights``. Shapes as in :func:`focal_loss` and :func:`ego_loss`.
    """
    weights = None if config.class_weights is None else torch.tensor(config.class_weights, device=class_logits.device)
    gamma = config.focal_gamma if config.class_loss == "focal" else 0.0
    parts = {
        "class": focal_loss(class_logits, semantics, valid, gamma, weights),
        "lovasz": lovasz_softmax(class_logits, semantics, valid),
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
