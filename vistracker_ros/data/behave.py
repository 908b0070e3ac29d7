"""The BEHAVE sequence layout: one reader for generated sequences and real BEHAVE data.

    SEQ/
      info.json                      intrinsics, image size, fps, object category/template
      gt.json                        ground truth in the results format (optional)
      t0003.433/                     one folder per frame, named by its time in seconds
        k1.color.jpg                 the image
        k1.person_mask.png|jpg       human mask
        k1.obj_rend_mask.png|jpg     visible object mask (BEHAVE: or k1.obj_mask.*)
        k1.obj_rend_full.png|jpg     the object rendered alone (optional)
        k1.color.json                OpenPose-style {"body_joints": [25 × (x, y, conf)]}

Real BEHAVE sequences carry no intrinsics in info.json: the Kinect k1 intrinsics are
scaled to the image size. Masks are thresholded at 127 (BEHAVE's are JPEG).
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vistracker_ros.errors import VistrackerError
from vistracker_ros.geometry import KINECT_K1, CameraIntrinsics
from vistracker_ros.results import Results, load_results

__all__ = ["DETECTION_LAYOUTS", "BehaveFrame", "BehaveSequence", "SequenceError", "SequenceWriter", "frame_name",
           "single_frame_sequence"]

# The keypoint layouts a frame's k1.color.json may hold, by their key there (OpenPose's, and
# MediaPipe's own landmarks, which `bench detector` writes beside their BODY_25 mapping).
DETECTION_LAYOUTS = {"body25": "body_joints", "mediapipe33": "mediapipe33"}

_FRAME_RE = re.compile(r"^t(\d+)\.(\d{3})$")
_KINECT = "k1"


class SequenceError(VistrackerError, ValueError):
    """A sequence folder, frame or file that cannot be read."""


def frame_name(seconds: float) -> str:
    """BEHAVE's frame folder name: 't0003.433' for 3.433 s."""
    return f"t{seconds:08.3f}"


@dataclass
class BehaveFrame:
    """One frame. image (H, W, 3) uint8 RGB; masks (H, W) bool; keypoints (25, 3) x, y, conf."""

    name: str
    stamp_ns: int
    image: np.ndarray
    person_mask: np.ndarray
    object_mask: np.ndarray
    object_full_mask: np.ndarray | None
    keypoints: np.ndarray


def _stamp_ns(name: str) -> int:
    m = _FRAME_RE.match(name)
    return int(m.group(1)) * 1_000_000_000 + int(m.group(2)) * 1_000_000


class BehaveSequence:
    """Reads a sequence folder lazily, frame by frame."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise SequenceError(f"{self.root}: not a sequence folder")
        self.frames = sorted((p.name for p in self.root.iterdir() if p.is_dir() and _FRAME_RE.match(p.name)),
                             key=_stamp_ns)
        if not self.frames:
            raise SequenceError(f"{self.root}: no frame folders named like t0003.433")
        info_path = self.root / "info.json"
        try:
            self.info = json.loads(info_path.read_text()) if info_path.exists() else {}
        except (OSError, json.JSONDecodeError) as exc:
            raise SequenceError(f"{info_path}: unreadable ({exc})") from exc
        self.intrinsics = self._intrinsics()

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def fps(self) -> float:
        if "fps" in self.info:
            return float(self.info["fps"])
        stamps = np.array([_stamp_ns(n) for n in self.frames]) * 1e-9
        return float(1.0 / np.median(np.diff(stamps))) if len(stamps) > 1 else 30.0

    @property
    def object_category(self) -> str | None:
        obj = self.info.get("object") or {}
        if obj.get("category"):
            return obj["category"]
        if self.info.get("cat"):
            return self.info["cat"]
        parts = self.root.name.split("_")  # BEHAVE names: Date01_Sub01_backpack_back
        return parts[2] if len(parts) > 2 else None

    @property
    def object_template(self) -> str | None:
        return (self.info.get("object") or {}).get("template")

    @property
    def camera_height(self) -> float | None:
        """The camera's height above the floor, metres, where info.json gives it (the data
        engine writes it); None otherwise."""
        return self._info_float("camera_height")

    @property
    def camera_pitch(self) -> float | None:
        """The camera's optical axis' angle below the horizon, degrees (a camera without roll),
        where info.json gives it (the data engine writes it); None otherwise."""
        return self._info_float("camera_pitch")

    def known_floor(self) -> dict:
        """``camera_height`` and ``camera_pitch`` for ``prefit.run.run_prefit``, from info.json
        (the pitch None where it is not given); raises SequenceError without the height."""
        if self.camera_height is None:
            raise SequenceError(f"{self.root / 'info.json'}: no 'camera_height' (metres above the floor): the "
                                f"floor is not known for this sequence")
        return {"camera_height": self.camera_height, "camera_pitch": self.camera_pitch}

    def _info_float(self, key: str) -> float | None:
        value = self.info.get(key)
        if value is None:
            return None
        try:
            return float(value)
        except (TypeError, ValueError) as exc:
            raise SequenceError(f"{self.root / 'info.json'}: bad {key!r} {value!r}") from exc

    def _intrinsics(self) -> CameraIntrinsics:
        where = self.root / "info.json"
        if "intrinsics" in self.info:
            try:
                return CameraIntrinsics.from_dict(self.info["intrinsics"])
            except (KeyError, TypeError, ValueError) as exc:
                raise SequenceError(f"{where}: bad 'intrinsics' ({exc})") from exc
        first = self._path(self.frames[0], "color", (".jpg", ".png"))
        image = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise SequenceError(f"{first}: unreadable image (frame {self.frames[0]})")
        return KINECT_K1.scaled(image.shape[1], image.shape[0])

    def _path(self, name: str, stem: str, exts, required: bool = True) -> Path | None:
        for ext in exts:
            p = self.root / name / f"{_KINECT}.{stem}{ext}"
            if p.exists():
                return p
        if required:
            raise SequenceError(f"{self.root / name}: frame {name} has no {_KINECT}.{stem}{'|'.join(exts)}")
        return None

    def _mask(self, path: Path, name: str, shape) -> np.ndarray:
        m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise SequenceError(f"{path}: unreadable mask (frame {name})")
        if m.shape != shape:
            raise SequenceError(f"{path}: mask is {m.shape[1]}x{m.shape[0]}, the image {shape[1]}x{shape[0]} (frame {name})")
        return m > 127

    def frame(self, index: int) -> BehaveFrame:
        name = self.frames[index]
        color = self._path(name, "color", (".jpg", ".png"))
        image = cv2.imread(str(color), cv2.IMREAD_COLOR)
        if image is None:
            raise SequenceError(f"{color}: unreadable image (frame {name})")
        shape = image.shape[:2]
        masks = (".png", ".jpg")
        person = self._mask(self._path(name, "person_mask", masks), name, shape)
        obj_path = self._path(name, "obj_rend_mask", masks, required=False) or self._path(name, "obj_mask", masks)
        full_path = self._path(name, "obj_rend_full", masks, required=False)
        kp_path = self._path(name, "color", (".json",))
        try:
            joints = np.asarray(json.loads(kp_path.read_text())["body_joints"], np.float64).reshape(25, 3)
        except (OSError, json.JSONDecodeError, KeyError, ValueError) as exc:
            raise SequenceError(f"{kp_path}: needs 'body_joints' with 25 × 3 numbers (frame {name}): {exc}") from exc
        return BehaveFrame(
            name=name, stamp_ns=_stamp_ns(name), image=image[..., ::-1].copy(), person_mask=person,
            object_mask=self._mask(obj_path, name, shape),
            object_full_mask=None if full_path is None else self._mask(full_path, name, shape),
            keypoints=joints,
        )

    def keypoints(self, layout: str = "body25") -> np.ndarray:
        """(T, K, 3) detections of all frames, read from the k1.color.json files only: OpenPose's
        BODY_25 (``body_joints``), or with ``layout`` "mediapipe33" MediaPipe's 33 landmarks (the
        ``mediapipe33`` entry that ``bench detector`` writes)."""
        from vistracker_ros.body.layouts import layout_names

        key = DETECTION_LAYOUTS.get(layout)
        if key is None:
            raise SequenceError(f"{self.root}: no keypoints of layout {layout!r} in k1.color.json "
                                "(body25 or mediapipe33)")
        n = len(layout_names(layout))
        out = np.zeros((len(self.frames), n, 3))
        for i, name in enumerate(self.frames):
            path = self._path(name, "color", (".json",))
            try:
                out[i] = np.asarray(json.loads(path.read_text())[key], np.float64).reshape(n, 3)
            except (OSError, json.JSONDecodeError, KeyError, ValueError) as exc:
                raise SequenceError(f"{path}: needs '{key}' with {n} × 3 numbers (frame {name}): {exc}") from exc
        return out

    def ground_truth(self) -> Results | None:
        path = self.root / "gt.json"
        return load_results(path) if path.exists() else None


class SequenceWriter:
    """Writes a sequence folder frame by frame."""

    def __init__(self, root: str | Path, info: dict, jpeg_quality: int = 92) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / "info.json").write_text(json.dumps(info, indent=1))
        self._jpeg = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        self._png = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_BILEVEL, 1]

    def write_frame(self, name: str, image: np.ndarray, person_mask: np.ndarray, object_mask: np.ndarray,
                    object_full_mask: np.ndarray, keypoints: np.ndarray, keypoints_gt: np.ndarray) -> None:
        """image (H, W, 3) RGB uint8; masks (H, W) bool; keypoints (25, 3) detections and ground truth."""
        d = self.root / name
        d.mkdir(exist_ok=True)
        cv2.imwrite(str(d / f"{_KINECT}.color.jpg"), image[..., ::-1], self._jpeg)
        for stem, mask in (("person_mask", person_mask), ("obj_rend_mask", object_mask), ("obj_rend_full", object_full_mask)):
            cv2.imwrite(str(d / f"{_KINECT}.{stem}.png"), mask.astype(np.uint8) * 255, self._png)
        (d / f"{_KINECT}.color.json").write_text(json.dumps({
            "body_joints": np.round(keypoints, 2).reshape(-1).tolist(),
            "body_joints_gt": np.round(keypoints_gt, 3).reshape(-1).tolist(),
        }))


def single_frame_sequence(folder: str | Path, work: str | Path, category: str | None = None) -> BehaveSequence:
    """A photograph in the CHORE sample layout (``k1.color.jpg``, ``k1.person_mask.jpg``,
    ``k1.obj_mask.jpg``, ``k1.color.json``; no intrinsics: the Kinect k1's scaled to the image,
    as for real BEHAVE data) copied into ``work`` as a one-frame sequence."""
    import shutil

    folder, work = Path(folder), Path(work)
    frame_dir = work / frame_name(0.0)
    frame_dir.mkdir(parents=True, exist_ok=True)
    for name in ("k1.color.jpg", "k1.person_mask.jpg", "k1.obj_mask.jpg", "k1.color.json"):
        if not (folder / name).is_file():
            raise SequenceError(f"{folder}: no {name} (the CHORE sample layout)")
        shutil.copy(folder / name, frame_dir / name)
    (work / "info.json").write_text(json.dumps({"object": {"category": category}} if category else {}))
    return BehaveSequence(work)
