"""Body models behind one interface: Anny (default, two resolutions) and SMPL via smplx."""
from __future__ import annotations

from vistracker_ros.body.layouts import BANK, LAYOUTS, MAIN_JOINTS, layout_names
from vistracker_ros.body.parts import PART_NAMES

# The model's names are imported on first use (PEP 562): body.model imports torch and roma (3 s
# at every start), which what reads only the keypoint layouts (the ingest node, the CLI's
# parser, the data engine's programs) does not need.
_MODEL_NAMES = ("BodyModel", "BodyModelError", "BodyOutput", "BodyParams", "ShapedBody", "ShapedOutput", "scale_body")


def __getattr__(name: str):
    if name in _MODEL_NAMES:
        from vistracker_ros.body import model

        return getattr(model, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BANK",
    "LAYOUTS",
    "MAIN_JOINTS",
    "PART_NAMES",
    "ShapedBody",
    "ShapedOutput",
    "BodyModel",
    "BodyModelError",
    "BodyOutput",
    "BodyParams",
    "create_body_model",
    "layout_names",
    "scale_body",
]


def create_body_model(name: str = "anny", resolution: str = "full", model_path: str | None = None) -> "BodyModel":
    """Build a body model by name.

    Args:
        name: ``"anny"`` or ``"smpl"`` (SMPL files are the user's own, see ``model_path``).
        resolution: Anny only, ``"full"``, ``"fitting"`` or ``"fitting_body"`` (anny_body.py).
        model_path: SMPL only, the model file (.pkl/.npz) or its folder.
    """
    from vistracker_ros.body.model import BodyModelError

    if name == "anny":
        from vistracker_ros.body.anny_body import AnnyBody

        return AnnyBody(resolution)
    if name == "smpl":
        from vistracker_ros.body.smpl_body import SMPLBody

        if model_path is None:
            raise BodyModelError("body model 'smpl' needs model_path: the SMPL file of your licence")
        return SMPLBody(model_path)
    raise BodyModelError(f"unknown body model {name!r}; known: anny, smpl")
