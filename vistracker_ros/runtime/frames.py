"""A synchronised input frame and its checks (ROS-free, so the checks are tested without a graph)."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable, Generic, TypeVar

import numpy as np

from vistracker_ros.errors import InputError
from vistracker_ros.geometry import CameraIntrinsics

__all__ = ["BoundedQueue", "Frame", "FrameError", "validate_frame"]


class FrameError(InputError):
    """A frame whose parts do not fit together; ``reason`` names the check, the text which part and why."""


@dataclass
class Frame:
    """image (H, W, 3) uint8 RGB; masks (H, W) bool; keypoints (K, 3) x, y (px), confidence."""

    stamp_ns: int
    frame_id: str
    image: np.ndarray
    person_mask: np.ndarray
    object_mask: np.ndarray
    keypoints: np.ndarray
    layout: str
    intrinsics: CameraIntrinsics


def validate_frame(f: Frame, min_person_pixels: int = 1) -> None:
    """Raises FrameError when the parts disagree: sizes, an empty person mask, keypoints off the image.

    An empty *object* mask is valid: it is what full occlusion looks like.
    """
    h, w = f.image.shape[:2]
    for what, mask in (("person mask", f.person_mask), ("object mask", f.object_mask)):
        if mask.shape != (h, w):
            raise FrameError(f"{what} is {mask.shape[1]}x{mask.shape[0]}, the image {w}x{h}", "mask size differs from the image")
    if (f.intrinsics.width, f.intrinsics.height) != (w, h):
        raise FrameError(f"camera_info is for {f.intrinsics.width}x{f.intrinsics.height}, the image is {w}x{h}",
                         "camera_info size differs from the image")
    if int(f.person_mask.sum()) < min_person_pixels:
        raise FrameError(f"person mask is empty (fewer than {min_person_pixels} pixels)", "person mask empty")
    seen = f.keypoints[:, 2] > 0
    if not seen.any():
        raise FrameError("no keypoint has a confidence above 0", "no keypoint detected")
    x, y = f.keypoints[seen, 0], f.keypoints[seen, 1]
    margin = 0.5 * max(w, h)  # detectors extrapolate a little past the border, never this far
    if (x < -margin).any() or (x > w + margin).any() or (y < -margin).any() or (y > h + margin).any():
        raise FrameError(f"keypoints lie far outside the {w}x{h} image", "keypoints outside the image")


T = TypeVar("T")


class BoundedQueue(Generic[T]):
    """A FIFO of at most ``maxlen`` items; when full, ``policy`` drops the oldest item or the
    new one, and ``on_drop(item)`` hears of it. Not thread-safe by itself."""

    POLICIES = ("drop_oldest", "drop_newest")

    def __init__(self, maxlen: int, policy: str = "drop_oldest", on_drop: Callable[[T], None] | None = None):
        if maxlen < 1:
            raise ValueError(f"queue length {maxlen} must be ≥ 1")
        if policy not in self.POLICIES:
            raise ValueError(f"unknown drop policy {policy!r}; choose from {', '.join(self.POLICIES)}")
        self.maxlen, self.policy, self.on_drop = maxlen, policy, on_drop
        self._items: deque[T] = deque()

    def put(self, item: T) -> None:
        if len(self._items) >= self.maxlen:
            dropped = self._items.popleft() if self.policy == "drop_oldest" else item
            if self.on_drop is not None:
                self.on_drop(dropped)
            if dropped is item:
                return
        self._items.append(item)

    def get(self) -> T | None:
        return self._items.popleft() if self._items else None

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self):
        """The queued items, oldest first."""
        return iter(self._items)
