"""The person's 2D keypoints and mask from MediaPipe Pose.

MediaPipe 0.10.14's legacy pose solution, with ``model_complexity`` 1: the one landmark model
that ships inside the wheel (0 and 2 download theirs at run time, which fails offline). Its 33
landmarks are mapped to OpenPose BODY_25, the layout the prefit fits, by name: both are
entries of the body models' keypoint bank (``body.layouts``); BODY_25's neck and mid-hip are
midpoints, and its small toes, which MediaPipe lacks, get confidence 0.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import numpy as np

from vistracker_ros.body.layouts import convert_keypoints
from vistracker_ros.errors import VistrackerError

__all__ = ["TRACKING_CONFIDENCE", "DetectorError", "PersonDetection", "PersonDetector", "body25_from_mediapipe", "check_image"]

MODEL_COMPLEXITY = 1  # the model inside the wheel
# In video mode MediaPipe keeps tracking its person while the landmark model's own confidence
# stays above this, and detects afresh below it. At its default 0.5 it tracked a table as a
# person for 22 frames while the real one walked into view (test007; docs/detection.md).
TRACKING_CONFIDENCE = 0.7


class DetectorError(VistrackerError, ValueError):
    """The built-in detector: mediapipe missing, an image it cannot take, a bad object box."""


def in_image(keypoints: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(K, 3) x, y (px), confidence → the same with confidence 0 where the point lies outside
    an image of ``image_size`` = (width, height)."""
    out = np.array(keypoints, np.float64)
    w, h = image_size
    outside = (out[:, 0] < 0) | (out[:, 0] > w - 1) | (out[:, 1] < 0) | (out[:, 1] > h - 1)
    out[outside, 2] = 0.0
    return out


def body25_from_mediapipe(landmarks: np.ndarray, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """(33, 3) MediaPipe landmarks x, y (px), visibility → (25, 3) BODY_25 x, y (px), confidence
    (``body.layouts.convert_keypoints``); a keypoint outside the image (``image_size`` =
    (width, height)) gets 0."""
    landmarks = np.asarray(landmarks, np.float64)
    if landmarks.shape != (33, 3):
        raise DetectorError(f"MediaPipe landmarks have shape {landmarks.shape}, expected (33, 3)")
    out = convert_keypoints(landmarks, "mediapipe33", "body25")
    return out if image_size is None else in_image(out, image_size)


def check_image(rgb) -> None:
    """A DetectorError unless ``rgb`` is an (H, W, 3) uint8 RGB image."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise DetectorError(f"the detector takes (H, W, 3) uint8 RGB images, got {rgb.dtype} {rgb.shape}")


@dataclass
class PersonDetection:
    """One frame's person: ``landmarks`` (33, 3) MediaPipe x, y (px), visibility (0 outside the image);
    ``keypoints`` (25, 3) BODY_25 x, y (px), confidence; ``mask`` (H, W) bool."""

    landmarks: np.ndarray
    keypoints: np.ndarray
    mask: np.ndarray


class PersonDetector:
    """MediaPipe Pose on RGB frames of one stream (``video``: it tracks the person from frame to
    frame, faster than detecting anew; False for unrelated images).

    ``mask_threshold``: the segmentation's probability above which a pixel is the person's;
    ``min_tracking_confidence``: below it, MediaPipe looks for the person anew (TRACKING_CONFIDENCE).
    """

    def __init__(self, video: bool = True, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = TRACKING_CONFIDENCE, mask_threshold: float = 0.5) -> None:
        os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ logs one line per graph start
        # mediapipe 0.10.14 calls a protobuf method that protobuf 4.25 marks deprecated, once per graph.
        warnings.filterwarnings("ignore", message="SymbolDatabase.GetPrototype", category=UserWarning)
        try:
            from mediapipe.python.solutions import pose as mp_pose
        except ImportError as e:
            raise DetectorError(f"the built-in detector needs mediapipe 0.10.14 ({e}); ./quickstart.sh setup "
                                "installs it, or give masks and keypoints on topics instead") from e
        self.mask_threshold = mask_threshold
        self._pose = mp_pose.Pose(static_image_mode=not video, model_complexity=MODEL_COMPLEXITY,
                                  smooth_landmarks=video, enable_segmentation=True, smooth_segmentation=video,
                                  min_detection_confidence=min_detection_confidence,
                                  min_tracking_confidence=min_tracking_confidence)

    def __call__(self, rgb: np.ndarray) -> PersonDetection | None:
        """(H, W, 3) uint8 RGB → the person, or None where MediaPipe finds nobody."""
        check_image(rgb)
        rgb = np.asarray(rgb)
        h, w = rgb.shape[:2]
        result = self._pose.process(np.ascontiguousarray(rgb))
        if result.pose_landmarks is None:
            return None
        lm = np.array([[p.x * w, p.y * h, p.visibility] for p in result.pose_landmarks.landmark])
        mask = (result.segmentation_mask > self.mask_threshold if result.segmentation_mask is not None
                else np.zeros((h, w), bool))
        return PersonDetection(landmarks=in_image(lm, (w, h)), keypoints=body25_from_mediapipe(lm, (w, h)), mask=mask)

    def close(self) -> None:
        self._pose.close()
