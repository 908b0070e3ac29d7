"""The detector stage on a stream: each frame's person (keypoints, mask) and object mask, in order.

An ``OnlineStage`` (``runtime``). The person of a frame is found (MediaPipe, on a worker
thread: it releases the GIL) while the object mask of the frame before is tracked on the
caller's: on two cores a frame then costs the longer of the two instead of their sum. So it
holds one frame: each push returns the frame before it, ``flush`` the last. An object box
(x, y, w, h px) can come with any frame; the tracker starts (again) from it there.
While the object is lost, a frame that comes with the latest tracked object pose (and the
camera) re-seeds the mask tracker from the template's silhouette at that pose.
A person MediaPipe names as facing the camera whom the facing check (``detection.facing``)
sees turned away gets their landmarks' sides swapped, on the caller's thread too.
"""
from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch

from vistracker_ros.detection.object_mask import ObjectMaskTracker, parse_box
from vistracker_ros.detection.person import DetectorError, PersonDetection, PersonDetector, check_image

__all__ = ["BAD_BOX", "LOST", "NO_BOX", "NO_PERSON", "RESEEDED", "UNMIRRORED", "Detection", "DetectionInput",
           "DetectionStream"]

# What can go wrong in a frame (the node counts each on /diagnostics).
NO_PERSON = "no person found"
NO_BOX = "no object box yet: the object is not tracked"
BAD_BOX = "object box outside the image: ignored"
LOST = "object lost"
RESEEDED = "object re-seeded from the tracked pose"
UNMIRRORED = "person turned away: sides swapped"


@dataclass
class DetectionInput:
    """``image`` (H, W, 3) uint8 RGB; ``object_box`` (x, y, w, h) px to start the object's tracking
    here; ``object_pose`` the latest tracked (rotation (3, 3), translation (3,) m) in the camera
    frame, with the camera's ``intrinsics``, to re-seed a lost object from."""

    image: np.ndarray
    object_box: tuple | None = None
    object_pose: tuple[np.ndarray, np.ndarray] | None = None
    intrinsics: object = None


@dataclass
class Detection:
    """``keypoints`` (25, 3) BODY_25 x, y (px), confidence (all 0 where nobody was found);
    ``person_mask`` / ``object_mask`` (H, W) bool (empty where nothing was found, ``object_mask``
    None when the stream tracks no object); ``notes``: what went wrong in this frame, for the
    node's /diagnostics (no person, object lost, a bad box); ``person_ms`` / ``object_ms``: the
    time MediaPipe and the mask tracker took on it (they overlap with the next and previous
    frame's); ``landmarks`` (33, 3): MediaPipe's own, x, y (px), visibility, 0 outside the image
    and where nobody was found (the prefit fits them in place of ``keypoints`` with layout
    ``mediapipe33``)."""

    keypoints: np.ndarray
    person_mask: np.ndarray
    object_mask: np.ndarray | None
    notes: tuple[str, ...] = ()
    person_ms: float = 0.0
    object_ms: float = 0.0
    landmarks: np.ndarray | None = None


def _timed(detector: PersonDetector, image: np.ndarray) -> tuple[PersonDetection | None, float]:
    t0 = time.perf_counter()
    return detector(image), 1000 * (time.perf_counter() - t0)


class DetectionStream:
    def __init__(self, person: PersonDetector, tracker: ObjectMaskTracker | None = None, template=None,
                 facing=None) -> None:
        """``template``: the object's ``ObjectTemplate``, for re-seeding from tracked poses (None: never);
        ``facing``: a ``detection.facing.FacingCheck`` (None: MediaPipe's sides as they come)."""
        self.person, self.tracker, self.template, self.facing = person, tracker, template, facing
        # One thread: MediaPipe's video mode takes the frames in order.
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="mediapipe")
        self._held: tuple[int, DetectionInput, Future] | None = None

    @property
    def pending(self) -> int:
        return 0 if self._held is None else 1

    def push(self, stamp_ns: int, inputs: DetectionInput) -> list[tuple[int, Detection]]:
        check_image(inputs.image)   # a bad image is this frame's error, before anything is held
        future = self._worker.submit(_timed, self.person, np.ascontiguousarray(inputs.image))
        held, self._held = self._held, (stamp_ns, inputs, future)
        return self._finish(held)

    def flush(self) -> list[tuple[int, Detection]]:
        held, self._held = self._held, None
        return self._finish(held)

    def close(self) -> None:
        self._worker.shutdown()
        self.person.close()

    def detect(self, inputs: DetectionInput) -> Detection:
        """One frame at once (no overlap with another): the person, then the object."""
        return self._object(inputs, *_timed(self.person, inputs.image))

    def _finish(self, held) -> list[tuple[int, Detection]]:
        if held is None:
            return []
        stamp, inputs, future = held
        return [(stamp, self._object(inputs, *future.result()))]

    def _object(self, inputs: DetectionInput, person: PersonDetection | None, person_ms: float) -> Detection:
        # The facing check and the segmenter run torch on this thread with one thread of its own
        # (torch's count is per thread): MediaPipe's graph takes the other core, and a second
        # torch thread fighting it made a frame cost 60 ms against 37 (3 test sequences).
        before = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._object_single(inputs, person, person_ms)
        finally:
            torch.set_num_threads(before)

    def _object_single(self, inputs: DetectionInput, person: PersonDetection | None, person_ms: float) -> Detection:
        t0 = time.perf_counter()
        image = inputs.image
        h, w = image.shape[:2]
        notes = []
        if person is not None and self.facing is not None:
            swapped = self.facing(image, person)
            if swapped is not None:
                person = swapped
                notes.append(UNMIRRORED)
        if person is None:
            notes.append(NO_PERSON)
            keypoints, person_mask, landmarks = np.zeros((25, 3)), np.zeros((h, w), bool), np.zeros((33, 3))
        else:
            keypoints, person_mask, landmarks = person.keypoints, person.mask, person.landmarks
        if self.tracker is None:
            return Detection(keypoints, person_mask, None, tuple(notes), person_ms, landmarks=landmarks)
        if inputs.object_box is not None:
            try:
                self.tracker.start(box=parse_box(inputs.object_box, (w, h)))
            except DetectorError:
                notes.append(BAD_BOX)
        if not self.tracker.started:
            notes.append(NO_BOX)
            return Detection(keypoints, person_mask, np.zeros((h, w), bool), tuple(notes), person_ms,
                             landmarks=landmarks)
        seed = None
        k = inputs.intrinsics
        if (self.tracker.lost_frames and self.template is not None and inputs.object_pose is not None
                and k is not None and (k.width, k.height) == (w, h)):
            seed = self.template.silhouette(*inputs.object_pose, k)
            if seed.any():
                notes.append(RESEEDED)
        track = self.tracker.track(image, person_mask, seed_mask=seed)
        if track.lost:
            notes.append(LOST)
        return Detection(keypoints, person_mask, track.mask, tuple(notes), person_ms,
                         1000 * (time.perf_counter() - t0), landmarks)
