"""Shared occupancy conventions: grid, classes, ego vehicle, boxes, agent tables, warps, conversion, IoU.

The decomposition of voxels into agent instances (scikit-learn's DBSCAN) is
:mod:`adr1.occupancy.instances`, imported on its own.
"""

from adr1.occupancy.agents import AgentRow, AgentTable
from adr1.occupancy.boxes import (
    BoxColumns,
    box_columns,
    box_columns_batch,
    box_voxels,
    box_z_range,
    level_mask,
    point_columns,
    rasterise_boxes,
    rectangle_corners,
    surface_level,
    voxel_top,
)
from adr1.occupancy.classes import (
    CLASS_ID,
    CLASS_NAMES,
    CLASSES,
    DRIVABLE,
    DYNAMIC,
    FREE,
    GROUND,
    NON_DRIVABLE,
    NUM_CLASSES,
    OBSTACLE,
    PALETTE,
    STATIC_OBSTACLE,
    check_class_ids,
    class_mask,
)
from adr1.occupancy.components import component_sizes, connected_components
from adr1.occupancy.convert import conversion_factors, convert_instances, convert_mask, convert_semantics
from adr1.occupancy.contact import ego_overlap, footprint_surface, offroad_fraction, surface_class, surface_index
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z, NAVSIM_EGO, EgoSpec, ego_body_levels, ego_columns, ego_footprints, stamp_ego
from adr1.occupancy.grid import GRID_PRESETS, OCC3D, TINY, GridMismatchError, GridSpec, grid_preset
from adr1.occupancy.iou import SEMANTIC_CLASSES, BinaryIoU, SemanticIoU, percent
from adr1.occupancy.warp import (
    anchor_transforms,
    check_rigid,
    compose_poses,
    invert_transform,
    is_planar,
    matrix_from_quaternion,
    matrix_to_pose,
    pose_to_matrix,
    relative_pose,
    se2_matrix,
    transform_points,
    warp_sequence,
    warp_volume,
    wrap_angle,
)

__all__ = [
    "AgentRow", "AgentTable",
    "SEMANTIC_CLASSES", "BinaryIoU", "SemanticIoU", "percent",
    "ego_overlap", "footprint_surface", "offroad_fraction", "surface_class", "surface_index",
    "CLASS_ID", "CLASS_NAMES", "CLASSES", "DRIVABLE", "DYNAMIC", "FREE", "GROUND", "NON_DRIVABLE",
    "NUM_CLASSES", "OBSTACLE", "PALETTE", "STATIC_OBSTACLE", "check_class_ids", "class_mask",
    "FLAT_GROUND_TOP_Z", "NAVSIM_EGO", "EgoSpec", "ego_body_levels", "ego_columns", "ego_footprints", "stamp_ego",
    "GRID_PRESETS", "OCC3D", "TINY", "GridMismatchError", "GridSpec", "grid_preset",
    "BoxColumns", "box_columns", "box_columns_batch", "box_voxels", "box_z_range", "level_mask", "point_columns",
    "rasterise_boxes", "rectangle_corners", "surface_level", "voxel_top",
    "component_sizes", "connected_components",
    "conversion_factors", "convert_instances", "convert_mask", "convert_semantics",
    "anchor_transforms", "check_rigid", "compose_poses", "invert_transform", "is_planar",
    "matrix_from_quaternion", "matrix_to_pose", "pose_to_matrix", "relative_pose", "se2_matrix",
    "transform_points", "warp_sequence", "warp_volume", "wrap_angle",
]
