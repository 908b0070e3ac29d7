"""The one results format: every stage's output, every baseline and the ground truth.

A results file is JSON::

    {
      "format": "vistracker-results", "version": 1,
      "body_model": "anny",                       # the BodyModel name the parameters are for
      "object": {"category": "basketball", "template": null},  # or a mesh path in "template"
      "fps": 30.0,
      "frames": [
        {"name": "t0003.433", "stamp_ns": 3433000000, "valid": true,
         "body": {"global_orient": [3], "body_pose": [J][3], "transl": [3], "shape": [S]},
         "object": {"rotation": [3][3], "translation": [3], "visibility": 0.83},
         "contacts": {...}}                        # optional, stage specific
      ]
    }

Units: metres and radians (axis-angle); ``stamp_ns`` is the source image's header stamp in
nanoseconds; ``valid`` is false for a frame a stage saw but could not process (its
``body``/``object`` may then be null). Object poses map template to camera:
v_cam = rotation · v_template + translation.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from vistracker_ros.errors import VistrackerError

__all__ = [
    "FORMAT",
    "RESULTS_FILENAMES",
    "FrameResult",
    "Results",
    "ResultsError",
    "load_results",
    "save_results",
]

FORMAT = "vistracker-results"
VERSION = 1
# What a folder may hold, in the order looked for.
RESULTS_FILENAMES = ("results.json", "gt.json")


class ResultsError(VistrackerError, ValueError):
    """A results file that cannot be read or does not follow the format."""


@dataclass
class FrameResult:
    """One frame. Body arrays: global_orient (3,), body_pose (J, 3), transl (3,), shape (S,)."""

    name: str
    stamp_ns: int
    valid: bool = True
    body: dict[str, np.ndarray] | None = None
    object_rotation: np.ndarray | None = None
    object_translation: np.ndarray | None = None
    object_visibility: float | None = None
    contacts: dict[str, Any] | None = None

    @property
    def stamp(self) -> float:
        """Seconds."""
        return self.stamp_ns * 1e-9


@dataclass
class Results:
    body_model: str
    object_category: str | None
    object_template: str | None = None
    fps: float | None = None
    frames: list[FrameResult] = field(default_factory=list)

    @property
    def object_spec(self) -> str | None:
        """What ``objects.load_template`` takes: the template path, else the category."""
        return self.object_template or self.object_category

    def stacked_body(self, frames: list[FrameResult] | None = None) -> dict[str, np.ndarray]:
        """Body arrays of the given frames stacked along a new first axis."""
        frames = self.frames if frames is None else frames
        keys = ("global_orient", "body_pose", "transl", "shape")
        return {k: np.stack([np.asarray(f.body[k], np.float32) for f in frames]) for k in keys}

    def with_bodies(self, arrays: dict[str, np.ndarray]) -> "Results":
        """The same results with each frame's body replaced by row i of ``arrays`` (body arrays
        stacked over the frames, as ``stacked_body`` gives them); all else kept."""
        return replace(self, frames=[replace(f, body={k: arrays[k][i] for k in arrays})
                                     for i, f in enumerate(self.frames)])


def _floats(value, shape: tuple[int, ...] | None, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ResultsError(f"{where}: not an array of numbers") from exc
    if shape is not None and arr.shape != shape:
        raise ResultsError(f"{where}: shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise ResultsError(f"{where}: holds NaN or infinite values")
    return arr


def _frame_from_json(d: dict, where: str) -> FrameResult:
    try:
        name = str(d["name"])
        stamp_ns = int(d["stamp_ns"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultsError(f"{where}: needs 'name' and an integer 'stamp_ns'") from exc
    where = f"{where} ({name})"
    frame = FrameResult(name=name, stamp_ns=stamp_ns, valid=bool(d.get("valid", True)))
    body = d.get("body")
    if body is not None:
        try:
            frame.body = {
                "global_orient": _floats(body["global_orient"], (3,), f"{where} body.global_orient"),
                "body_pose": _floats(body["body_pose"], None, f"{where} body.body_pose"),
                "transl": _floats(body["transl"], (3,), f"{where} body.transl"),
                "shape": _floats(body["shape"], None, f"{where} body.shape"),
            }
        except KeyError as exc:
            raise ResultsError(f"{where}: body lacks {exc}") from exc
        if frame.body["body_pose"].ndim != 2 or frame.body["body_pose"].shape[1] != 3:
            raise ResultsError(f"{where} body.body_pose: shape {frame.body['body_pose'].shape}, expected (J, 3)")
    obj = d.get("object")
    if obj is not None:
        try:
            frame.object_rotation = _floats(obj["rotation"], (3, 3), f"{where} object.rotation")
            frame.object_translation = _floats(obj["translation"], (3,), f"{where} object.translation")
        except KeyError as exc:
            raise ResultsError(f"{where}: object lacks {exc}") from exc
        if abs(np.linalg.det(frame.object_rotation) - 1.0) > 1e-3:
            raise ResultsError(f"{where} object.rotation: not a rotation (det {np.linalg.det(frame.object_rotation):.4f})")
        vis = obj.get("visibility")
        frame.object_visibility = None if vis is None else float(vis)
    frame.contacts = d.get("contacts")
    if frame.valid and frame.body is None:
        raise ResultsError(f"{where}: a valid frame needs a body")
    return frame


def _frame_to_json(f: FrameResult) -> dict:
    out: dict[str, Any] = {"name": f.name, "stamp_ns": int(f.stamp_ns), "valid": bool(f.valid)}
    out["body"] = None if f.body is None else {k: np.asarray(v, np.float64).round(7).tolist() for k, v in f.body.items()}
    if f.object_rotation is None:
        out["object"] = None
    else:
        vis = f.object_visibility
        out["object"] = {
            "rotation": np.asarray(f.object_rotation, np.float64).round(9).tolist(),
            "translation": np.asarray(f.object_translation, np.float64).round(7).tolist(),
            "visibility": None if vis is None or math.isnan(vis) else float(vis),
        }
    if f.contacts is not None:
        out["contacts"] = f.contacts
    return out


def _resolve(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        for name in RESULTS_FILENAMES:
            if (path / name).is_file():
                return path / name
        raise ResultsError(f"folder {path} holds no results file (looked for {', '.join(RESULTS_FILENAMES)})")
    if not path.is_file():
        raise ResultsError(f"results file {path} does not exist")
    return path


def load_results(path: str | Path) -> Results:
    """Read a results file, or the results file of a folder (``RESULTS_FILENAMES``)."""
    file = _resolve(path)
    try:
        doc = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ResultsError(f"cannot read results file {file}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ResultsError(f"{file} is not a {FORMAT} file (no 'format': '{FORMAT}')")
    if int(doc.get("version", 0)) > VERSION:
        raise ResultsError(f"{file} has format version {doc.get('version')}; this reader knows up to {VERSION}")
    obj = doc.get("object") or {}
    results = Results(
        body_model=str(doc.get("body_model", "anny")),
        object_category=obj.get("category"),
        object_template=obj.get("template"),
        fps=None if doc.get("fps") is None else float(doc["fps"]),
    )
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise ResultsError(f"{file}: 'frames' must be a list")
    results.frames = [_frame_from_json(f, f"{file} frame {i}") for i, f in enumerate(frames)]
    return results


def save_results(results: Results, path: str | Path) -> Path:
    """Write results as JSON; a folder path gets ``results.json`` inside it."""
    path = Path(path)
    if path.is_dir() or path.suffix == "":
        path.mkdir(parents=True, exist_ok=True)
        path = path / RESULTS_FILENAMES[0]
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "body_model": results.body_model,
        "object": {"category": results.object_category, "template": results.object_template},
        "fps": results.fps,
        "frames": [_frame_to_json(f) for f in results.frames],
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, separators=(",", ":")))
    tmp.replace(path)  # never leave a half-written file behind
    return path
