"""The Risk Foreseeing Benchmark (RFB) and the 4D-forecasting metrics, and their runner.

Metrics accumulate over a whole benchmark (intersections and unions summed over every clip
and future frame before dividing) and report percent: G-IoU, f-IoU (inside V_crit), DAF,
mIoU / IoU at 1, 2, 3 s, and risk detection from the reward's safety penalty. See
docs/benchmark.md for the definitions; ``adr1 rfb`` runs it from the command line.
"""

from adr1.benchmark.config import DEFAULT_RISK_THRESHOLD, RFBConfig
from adr1.benchmark.iou import SEMANTIC_CLASSES, BinaryIoU, SemanticIoU, percent
from adr1.benchmark.metrics import DynamicAgentFidelity, FailureIoU, ForecastIoU, RFBMetrics, RiskDetection
from adr1.benchmark.regions import CRITICAL_MARGIN_M, critical_columns, critical_volume, dilated_box_voxels, sweep_poses
from adr1.benchmark.report import format_table, per_failure_type_figure, write_outputs
from adr1.benchmark.runner import open_store, run_rfb

__all__ = [
    "DEFAULT_RISK_THRESHOLD", "RFBConfig",
    "SEMANTIC_CLASSES", "BinaryIoU", "SemanticIoU", "percent",
    "DynamicAgentFidelity", "FailureIoU", "ForecastIoU", "RFBMetrics", "RiskDetection",
    "CRITICAL_MARGIN_M", "critical_columns", "critical_volume", "dilated_box_voxels", "sweep_poses",
    "format_table", "per_failure_type_figure", "write_outputs",
    "open_store", "run_rfb",
]
