"""How well a scene tokenizer reconstructs frames: what any world model built on it can at best imagine.

A forecaster predicts codes and the tokenizer's decoder turns them into voxels, so the decoder's
reconstruction of the true frame bounds every learned world model (the RFB "tokenizer ceiling").
:func:`reconstruction_quality` measures that bound on a few frames in the units the benchmark
uses: per-class IoU and mIoU over classes 0..16 (:mod:`adr1.occupancy.classes`), the binary IoU of obstacles
(any class but free and ground: what f-IoU counts) and of dynamic classes (what DAF counts), the
ego body's IoU, and the distance in metres between the ego centroids of the decoded and the
true frame (what the fidelity loss needs the decoder to draw).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from adr1.occupancy.classes import DYNAMIC, OBSTACLE, class_mask
from adr1.occupancy.iou import BinaryIoU, SemanticIoU
from adr1.world_model.fidelity import ego_centroid
from adr1.world_model.tokenizer import SceneTokenizer, class_ids

_OBSTACLE = torch.from_numpy(class_mask(OBSTACLE))
_DYNAMIC = torch.from_numpy(class_mask(DYNAMIC))


@torch.no_grad()
def reconstruction_quality(model: SceneTokenizer, batches: Iterable[dict[str, torch.Tensor]]) -> dict[str, object]:
    """Encode and decode every frame of ``batches`` (``semantics``, ``ego``, ``valid`` as
    :class:`~adr1.world_model.train_tokenizer.FrameSampler` gives them) and compare with the truth.

    Returns ``{"miou", "per_class", "obstacle_iou", "dynamic_iou", "ego_iou", "ego_centroid_m", "frames"}``:
    IoUs in percent over all valid voxels of all frames (``None`` where neither side has the
    class), ``ego_centroid_m`` the mean over frames with an ego of the distance in metres between
    the soft-argmax ego centroids of the decoded and of the true body (``None`` without such frames).
    The model is put in eval mode for the call and restored afterwards; it runs on the device of its
    parameters (the CPU for a model without any).
    """
    device = next(model.parameters(), torch.empty(0)).device
    was_training = model.training
    model.eval()
    semantic, obstacle, dynamic, ego_iou = SemanticIoU(), BinaryIoU(), BinaryIoU(), BinaryIoU()
    distances: list[torch.Tensor] = []
    frames = 0
    try:
        for batch in batches:
            semantics, ego, valid = batch["semantics"].long(), batch["ego"].bool(), batch["valid"].bool()
            class_logits, ego_logits, _, _ = model(semantics.to(device), ego.to(device))
            class_logits, ego_logits = class_logits.float().cpu(), ego_logits.float().cpu()
            predicted = class_ids(class_logits)
            semantic.update(predicted.numpy(), semantics.numpy(), valid.numpy())
            obstacle.update(_OBSTACLE[predicted].numpy(), _OBSTACLE[semantics].numpy(), valid.numpy())
            dynamic.update(_DYNAMIC[predicted].numpy(), _DYNAMIC[semantics].numpy(), valid.numpy())
            ego_iou.update((ego_logits > 0).numpy(), ego.numpy(), valid.numpy())
            has_ego = ego.flatten(1).any(1)
            if bool(has_ego.any()):
                # The true body as logits of +-30 gives its exact soft-argmax centroid.
                truth_centroid = ego_centroid(torch.where(ego[has_ego], 30.0, -30.0), model.config.grid)
                distances.append((ego_centroid(ego_logits[has_ego], model.config.grid) - truth_centroid).norm(dim=-1))
            frames += semantics.shape[0]
    finally:
        model.train(was_training)
    return {
        "miou": semantic.result(),
        "per_class": semantic.per_class(),
        "obstacle_iou": obstacle.result(),
        "dynamic_iou": dynamic.result(),
        "ego_iou": ego_iou.result(),
        "ego_centroid_m": float(torch.cat(distances).mean()) if distances else None,
        "frames": frames,
    }


def class_frequencies(batches: Iterable[dict[str, torch.Tensor]], num_classes: int, heights: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(class share float[C, Z], ego share float[Z])`` among the valid voxels of ``batches``, per height.

    Columns of the class share sum to 1 (a height with no valid voxel gets a uniform column);
    this is what :meth:`SceneTokenizer.init_output_bias` reads.
    """
    counts = np.zeros((num_classes, heights))
    ego_counts, totals = np.zeros(heights), np.zeros(heights)
    for batch in batches:
        semantics, ego, valid = batch["semantics"].numpy(), batch["ego"].numpy(), batch["valid"].numpy()
        for z in range(heights):
            keep = valid[..., z]
            counts[:, z] += np.bincount(semantics[..., z][keep].astype(np.int64), minlength=num_classes)[:num_classes]
            ego_counts[z] += ego[..., z][keep].sum()
            totals[z] += keep.sum()
    share = np.where(totals > 0, counts / np.maximum(totals, 1), 1.0 / num_classes)
    return torch.from_numpy(share).float(), torch.from_numpy(ego_counts / np.maximum(totals, 1)).float()
