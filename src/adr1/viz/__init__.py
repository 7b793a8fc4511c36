"""Pictures of occupancy: bird's-eye views, clip figures, PNGs and GIFs (x up, y left); the HTML report.

See :mod:`adr1.viz.bev` for the orientation and colour conventions, :mod:`adr1.viz.plans`
for plan-comparison pictures and :mod:`adr1.viz.report` for the HTML report.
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
    zoom_to_points,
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
from adr1.viz.plans import PlanFailure, plan_comparison_figure, plan_comparison_gif, plan_comparison_png, plan_failure
from adr1.viz.report import Figure, Section, Table, rows_from_results, write_html_report

__all__ = [
    "EGO_COLOR",
    "EGO_HIT_COLOR",
    "FREE_COLOR",
    "HEIGHT_SHADE",
    "INVALID_CLASS",
    "INVALID_COLORS",
    "bev_extent",
    "bev_image",
    "classes_in_view",
    "draw_frame",
    "shade_factor",
    "shaded_color",
    "top_view",
    "zoom_to_points",
    "FrameSequence",
    "FrameView",
    "as_sequence",
    "as_view",
    "clip_frame_figure",
    "clip_gif",
    "figure_to_array",
    "save_figure_png",
    "side_by_side_gif",
    "side_by_side_png",
    "views_figure",
    "write_gif",
    "PlanFailure",
    "plan_comparison_figure",
    "plan_comparison_gif",
    "plan_comparison_png",
    "plan_failure",
    "Figure",
    "Section",
    "Table",
    "rows_from_results",
    "write_html_report",
]
