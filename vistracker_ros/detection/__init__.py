"""Built-in detectors, for a camera or a video that brings no masks or keypoints of its own:
the person's keypoints and mask from MediaPipe Pose, the object's mask tracked frame to frame.

Not to be confused with ``data.detector``, the data engine's model of a detector's noise.
"""
from vistracker_ros.detection.object_mask import MaskTrack, ObjectMaskTracker, parse_box
from vistracker_ros.detection.person import DetectorError, PersonDetection, PersonDetector, body25_from_mediapipe
from vistracker_ros.detection.stream import Detection, DetectionInput, DetectionStream

__all__ = ["Detection", "DetectionInput", "DetectionStream", "DetectorError", "MaskTrack", "ObjectMaskTracker", "PersonDetection", "PersonDetector",
           "body25_from_mediapipe", "parse_box"]
