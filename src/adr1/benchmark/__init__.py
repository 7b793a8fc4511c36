"""The Risk Foreseeing Benchmark (RFB) and the 4D-forecasting metrics, and their runner.

Metrics accumulate over a whole benchmark (intersections and unions summed over every clip
and future frame before dividing) and report percent: G-IoU, f-IoU (inside V_crit), DAF,
surface fidelity, mIoU / IoU at 1, 2, 3 s, and risk detection from the reward's safety
penalty; ego-centred by default, the headline over failure clips, each with a log-bootstrap
interval, and ``compare_rfb`` pairs two results. See
docs/benchmark.md for the definitions; ``adr1 rfb`` runs it from the command line.
"""

from adr1.benchmark.config import DEFAULT_RISK_THRESHOLD, RFBConfig
from adr1.benchmark.intervals import GROUPS, HEADLINE_METRICS, compare_rfb, headline_intervals
from adr1.benchmark.metrics import (
    GROUND_CLASSES,
    DynamicAgentFidelity,
    FailureIoU,
    ForecastIoU,
    RFBMetrics,
    RiskDetection,
    SurfaceIoU,
)
from adr1.benchmark.regions import (
    CRITICAL_MARGIN_M,
    critical_columns,
    critical_columns_per_frame,
    critical_volume,
    dilated_box_voxels,
    footprint_columns_per_frame,
    sweep_poses,
)
from adr1.benchmark.report import format_table, per_failure_type_figure, write_outputs
from adr1.benchmark.result import RFBResult
from adr1.benchmark.runner import run_rfb
from adr1.occupancy.iou import SEMANTIC_CLASSES, BinaryIoU, SemanticIoU, percent

__all__ = [
    "DEFAULT_RISK_THRESHOLD",
    "RFBConfig",
    "SEMANTIC_CLASSES",
    "BinaryIoU",
    "SemanticIoU",
    "percent",
    "GROUPS",
    "HEADLINE_METRICS",
    "compare_rfb",
    "headline_intervals",
    "GROUND_CLASSES",
    "DynamicAgentFidelity",
    "FailureIoU",
    "ForecastIoU",
    "RFBMetrics",
    "RiskDetection",
    "SurfaceIoU",
    "CRITICAL_MARGIN_M",
    "critical_columns",
    "critical_columns_per_frame",
    "critical_volume",
    "dilated_box_voxels",
    "footprint_columns_per_frame",
    "sweep_poses",
    "format_table",
    "per_failure_type_figure",
    "write_outputs",
    "RFBResult",
    "run_rfb",
]
