"""Frame checks and the bounded queue's drop policies, without ROS."""
from __future__ import annotations

import numpy as np
import pytest

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.runtime import BoundedQueue, Frame, FrameError, validate_frame


def _frame(**change) -> Frame:
    person = np.zeros((48, 64), bool)
    person[10:30, 20:40] = True
    kp = np.column_stack([np.linspace(20, 40, 25), np.linspace(10, 30, 25), np.full(25, 0.8)])
    parts = dict(stamp_ns=1, frame_id="cam", image=np.zeros((48, 64, 3), np.uint8), person_mask=person,
                 object_mask=np.zeros((48, 64), bool), keypoints=kp, layout="body25",
                 intrinsics=CameraIntrinsics(60, 60, 32, 24, 64, 48))
    parts.update(change)
    return Frame(**parts)


def test_a_good_frame_passes_and_an_empty_object_mask_is_valid():
    validate_frame(_frame())


@pytest.mark.parametrize("change, message", [
    ({"object_mask": np.zeros((24, 32), bool)}, "object mask is 32x24, the image 64x48"),
    ({"person_mask": np.zeros((48, 64), bool)}, "person mask is empty"),
    ({"intrinsics": CameraIntrinsics(60, 60, 32, 24, 640, 480)}, "camera_info is for 640x480"),
    ({"keypoints": np.zeros((25, 3))}, "no keypoint"),
    ({"keypoints": np.column_stack([np.full(25, 900.0), np.full(25, 10.0), np.full(25, 0.9)])}, "far outside"),
])
def test_bad_frames_name_the_part(change, message):
    with pytest.raises(FrameError, match=message):
        validate_frame(_frame(**change))


@pytest.mark.parametrize("policy, kept, dropped", [("drop_oldest", [2, 3, 4], [0, 1]),
                                                    ("drop_newest", [0, 1, 2], [3, 4])])
def test_full_queue_drops_by_policy_and_reports_each(policy, kept, dropped):
    lost = []
    q = BoundedQueue(3, policy, on_drop=lost.append)
    for i in range(5):
        q.put(i)
    assert len(q) == 3 and [q.get() for _ in range(3)] == kept and q.get() is None
    assert lost == dropped


def test_unknown_policy_is_refused():
    with pytest.raises(ValueError, match="drop policy 'newest'"):
        BoundedQueue(3, "newest")
