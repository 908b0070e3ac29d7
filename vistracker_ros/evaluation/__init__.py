"""The paper's evaluation protocol and metrics."""
from vistracker_ros.evaluation.metrics import SurfaceSampler, acceleration_error_cm, chamfer_cm, v2v_cm
from vistracker_ros.evaluation.protocol import (
    EvaluationError,
    EvaluationReport,
    evaluate,
    format_table,
    match_frames,
)

__all__ = [
    "EvaluationError",
    "EvaluationReport",
    "SurfaceSampler",
    "acceleration_error_cm",
    "chamfer_cm",
    "evaluate",
    "format_table",
    "match_frames",
    "v2v_cm",
]
