"""Rigid object templates (the 20 BEHAVE categories or any mesh file) and their symmetries."""
from vistracker_ros.objects.symmetry import Symmetry, rotation_angle_deg
from vistracker_ros.objects.templates import (
    CATEGORIES,
    FACE_BUDGET,
    ObjectTemplate,
    ObjectTemplateError,
    build_category,
    load_template,
)

__all__ = [
    "CATEGORIES",
    "FACE_BUDGET",
    "ObjectTemplate",
    "ObjectTemplateError",
    "Symmetry",
    "build_category",
    "load_template",
    "rotation_angle_deg",
]
