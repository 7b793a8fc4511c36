"""Connected components of boolean voxel masks (indexed ``[x, y, z]``)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

_RANK = {6: 1, 18: 2, 26: 3}


def connected_components(mask: np.ndarray, connectivity: int = 26) -> tuple[np.ndarray, int]:
    """Label the connected components of ``mask`` bool[X, Y, Z].

    ``connectivity`` is the neighbourhood: 26 (faces, edges and corners, the default), 18
    (faces and edges) or 6 (faces). Returns ``(labels int32[X, Y, Z], count)`` with
    background 0 and components numbered ``1..count``.
    """
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ or mask.ndim != 3:
        raise ValueError(f"connected_components: mask must be bool[X, Y, Z], got {mask.dtype}{list(mask.shape)}")
    if connectivity not in _RANK:
        raise ValueError(f"connected_components: connectivity must be 6, 18 or 26, got {connectivity}")
    structure = ndimage.generate_binary_structure(3, _RANK[connectivity])
    labels, count = ndimage.label(mask, structure=structure, output=np.int32)
    return labels, int(count)


def component_sizes(labels: np.ndarray, count: int) -> np.ndarray:
    """Voxel counts int64[count] of components ``1..count`` in ``labels`` (entry ``i`` is label ``i + 1``)."""
    return np.bincount(np.asarray(labels).ravel(), minlength=count + 1)[1 : count + 1]
