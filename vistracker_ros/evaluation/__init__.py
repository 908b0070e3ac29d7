"""The paper's evaluation protocol and metrics."""
from vistracker_ros.evaluation.metrics import (SurfaceSampler, acceleration_error_cm, chamfer_cm, mask_height,
                                              mask_iou, v2v_cm)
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
    "mask_height",
    "mask_iou",
    "match_frames",
    "v2v_cm",
]
