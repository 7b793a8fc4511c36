"""Pictures of occupancy: bird's-eye views, clip figures, PNGs and GIFs (x up, y left).

See :mod:`adr1.viz.bev` for the orientation and colour conventions.
"""

from adr1.viz.bev import (
    EGO_COLOR,
    EGO_HIT_COLOR,
    FREE_COLOR,
    HEIGHT_SHADE,
    INVALID_CLASS,
    INVALID_COLORS,
    bev_extent,
    bev_image,
    classes_in_view,
    draw_frame,
    shade_factor,
    shaded_color,
    top_view,
)
from adr1.viz.clip_views import (
    FrameSequence,
    FrameView,
    as_sequence,
    as_view,
    clip_frame_figure,
    clip_gif,
    figure_to_array,
    save_figure_png,
    side_by_side_gif,
    side_by_side_png,
    views_figure,
    write_gif,
)

__all__ = [
    "EGO_COLOR", "EGO_HIT_COLOR", "FREE_COLOR", "HEIGHT_SHADE", "INVALID_CLASS", "INVALID_COLORS",
    "bev_extent", "bev_image", "classes_in_view", "draw_frame", "shade_factor", "shaded_color", "top_view",
    "FrameSequence", "FrameView", "as_sequence", "as_view", "clip_frame_figure", "clip_gif",
    "figure_to_array", "save_figure_png", "side_by_side_gif", "side_by_side_png", "views_figure", "write_gif",
]
