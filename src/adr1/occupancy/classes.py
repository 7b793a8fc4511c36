"""The Occ3D / nuScenes-lidarseg class table, its groups and its colours.

Class ids are stable and are never remapped: 0..16 are objects and stuff, 17 is free
space. The ego vehicle is *not* a class; it lives in a separate boolean channel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OccClass:
    """One semantic class: its stable id, name, group and display colour (RGB 0..255)."""

    id: int
    name: str
    group: str
    color: tuple[int, int, int]


# Colours: the nuScenes-lidarseg palette as used by Occ3D's visualiser.
CLASSES: tuple[OccClass, ...] = (
    OccClass(0, "others", "static_obstacle", (0, 0, 0)),
    OccClass(1, "barrier", "static_obstacle", (112, 128, 144)),
    OccClass(2, "bicycle", "dynamic", (220, 20, 60)),
    OccClass(3, "bus", "dynamic", (255, 127, 80)),
    OccClass(4, "car", "dynamic", (255, 158, 0)),
    OccClass(5, "construction_vehicle", "dynamic", (233, 150, 70)),
    OccClass(6, "motorcycle", "dynamic", (255, 61, 99)),
    OccClass(7, "pedestrian", "dynamic", (0, 0, 230)),
    OccClass(8, "traffic_cone", "static_obstacle", (47, 79, 79)),
    OccClass(9, "trailer", "dynamic", (255, 140, 0)),
    OccClass(10, "truck", "dynamic", (255, 99, 71)),
    OccClass(11, "driveable_surface", "ground", (0, 207, 191)),
    OccClass(12, "other_flat", "ground", (175, 0, 75)),
    OccClass(13, "sidewalk", "ground", (75, 0, 75)),
    OccClass(14, "terrain", "ground", (112, 180, 60)),
    OccClass(15, "manmade", "static_obstacle", (222, 184, 135)),
    OccClass(16, "vegetation", "static_obstacle", (0, 175, 0)),
    OccClass(17, "free", "free", (255, 255, 255)),
)

NUM_CLASSES = len(CLASSES)
"""18: the number of semantic ids including free."""
FREE = 17
CLASS_NAMES: tuple[str, ...] = tuple(c.name for c in CLASSES)
CLASS_ID: dict[str, int] = {c.name: c.id for c in CLASSES}

DYNAMIC: frozenset[int] = frozenset({2, 3, 4, 5, 6, 7, 9, 10})
STATIC_OBSTACLE: frozenset[int] = frozenset({0, 1, 8, 15, 16})
OBSTACLE: frozenset[int] = DYNAMIC | STATIC_OBSTACLE
GROUND: frozenset[int] = frozenset({11, 12, 13, 14})
DRIVABLE: frozenset[int] = frozenset({11})
NON_DRIVABLE: frozenset[int] = frozenset({12, 13, 14, 16})
FREE_CLASSES: frozenset[int] = frozenset({FREE})

PALETTE = np.array([c.color for c in CLASSES], dtype=np.uint8)
"""uint8[18, 3]: RGB colour per class id."""


def class_mask(ids: frozenset[int] | set[int]) -> np.ndarray:
    """bool[18] lookup table: ``class_mask(G)[semantics]`` marks voxels whose class is in ``G``."""
    table = np.zeros(NUM_CLASSES, dtype=bool)
    table[list(ids)] = True
    return table


def check_class_ids(semantics: np.ndarray, where: str) -> None:
    """Raise ``ValueError`` naming ``where`` if any id is outside ``0..17``."""
    if semantics.dtype.kind not in "ui":
        raise ValueError(f"{where}: semantics must be an integer array, got dtype {semantics.dtype}")
    if semantics.size and (int(semantics.max()) >= NUM_CLASSES or int(semantics.min()) < 0):
        bad = np.unique(semantics[(semantics >= NUM_CLASSES) | (semantics < 0)])
        raise ValueError(f"{where}: class ids {bad[:8].tolist()} are out of range 0..{NUM_CLASSES - 1}")
