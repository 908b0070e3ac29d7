"""The ingest node fed bad messages: each is reported on /diagnostics, the node goes on,
and every good frame is handed on with the image's stamp."""
from __future__ import annotations

import math

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, JointState

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.nodes.ingest_node import IngestNode
from vistracker_ros.nodes.messages import camera_info_to_msg, image_to_msg, keypoints_to_msg, mask_to_msg

W, H = 64, 48


def _frame(i: int, stamp: int, fault: str | None):
    rng = np.random.default_rng(i)
    image = image_to_msg(rng.integers(0, 255, (H, W, 3), dtype=np.uint8), stamp, "camera")
    person = np.zeros((H, W), bool)
    person[10:40, 20:40] = True
    kp = np.column_stack([rng.uniform(20, 40, 25), rng.uniform(10, 40, 25), np.full(25, 0.9)])
    if fault == "encoding":
        image.encoding = "32FC1"
    if fault == "empty mask":
        person[:] = False
    if fault == "nan":
        kp[5, 1] = math.nan
    person_msg = mask_to_msg(person, stamp, "camera")
    if fault == "size":
        person_msg = mask_to_msg(np.ones((H // 2, W // 2), bool), stamp, "camera")
    return [("image", image), ("info", camera_info_to_msg(CameraIntrinsics(80, 80, W / 2, H / 2, W, H), stamp,
                                                          "camera")),
            ("person", person_msg), ("object", mask_to_msg(np.zeros((H, W), bool), stamp, "camera")),
            ("kp", keypoints_to_msg(kp, "body25", stamp, "camera"))]


def test_bad_messages_are_reported_and_good_frames_go_on(ros_context, spin_until, peer):
    node = IngestNode(context=ros_context, parameter_overrides=[
        Parameter("reliable_input", value=True), Parameter("input_depth", value=100),
        Parameter("diagnostics_period", value=0.2), Parameter("slop", value=0.0)])
    kinds = {"image": (Image, "camera/image_raw"), "info": (CameraInfo, "camera/camera_info"),
             "person": (Image, "camera/person_mask"), "object": (Image, "camera/object_mask"),
             "kp": (JointState, "camera/keypoints")}
    p = peer(node, kinds, (JointState, "frame/keypoints"))
    executor, pubs, out = p.executor, p.pubs, p.got
    assert spin_until(executor, p.connected)

    faults = {3: "encoding", 6: "size", 9: "empty mask", 12: "nan"}
    stamps = [10**9 + i * 33_000_000 for i in range(18)]
    stamps[15] = stamps[14]         # repeated
    stamps[16] = stamps[13] - 1000  # out of order
    good = []
    for i, stamp in enumerate(stamps):
        for key, msg in _frame(i, stamp, faults.get(i)):
            pubs[key].publish(msg)
            executor.spin_once(timeout_sec=0.002)
        if i not in faults and i not in (15, 16):
            good.append(stamp)

    assert spin_until(executor, lambda: len(out) == len(good), timeout=10.0), (len(out), node.stats.dropped)
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in out] == good
    latest = p.latest
    assert spin_until(executor, lambda: latest().get("processed") == str(len(good)), timeout=5.0)
    values = latest()
    # One fixed key per reason (the details go to the log); each bad frame counts once.
    for reason in ("image: unsupported encoding", "mask size differs from the image", "person mask empty",
                   "malformed keypoints", "repeated stamp", "stamp out of order"):
        assert f"dropped: {reason}" in values, (reason, values)
    assert values["received"] == str(len(stamps)) and values["dropped"] == "6"
    # The healthy partners of a bad message go at once, counted as such, not as unmatched.
    assert int(values["dropped: another message of the frame rejected"]) >= 4
    assert not any(k.startswith("dropped: no match") for k in values)
    node.destroy_node()


def test_a_late_camera_info_is_waited_for_and_a_missing_one_falls_back(ros_context, spin_until, peer):
    from vistracker_ros.nodes.messages import camera_info_from_msg
    from vistracker_ros.nodes.stage import RELIABLE

    kinds = {"image": (Image, "camera/image_raw"), "person": (Image, "camera/person_mask"),
             "object": (Image, "camera/object_mask"), "kp": (JointState, "camera/keypoints")}
    overrides = [Parameter("reliable_input", value=True), Parameter("input_depth", value=100),
                 Parameter("slop", value=0.0), Parameter("intrinsics", value=[50.0, 50.0, 30.0, 20.0])]
    # Frame 0 comes before its camera_info's publisher is even known (as when discovery lags
    # behind the data): the frame waits for it and gets it, not the fallback.
    node = IngestNode(context=ros_context, parameter_overrides=[*overrides, Parameter("camera_info_wait", value=3.0)])
    p = peer(node, kinds, (CameraInfo, "frame/camera_info"))
    assert spin_until(p.executor, p.connected)
    frame = dict(_frame(0, 10**9, None))
    for key in kinds:
        p.pubs[key].publish(frame[key])
    spin_until(p.executor, lambda: False, timeout=0.2)
    assert not p.got
    info = p.node.create_publisher(CameraInfo, "camera/camera_info", RELIABLE)
    assert spin_until(p.executor, lambda: info.get_subscription_count() > 0)
    info.publish(frame["info"])
    assert spin_until(p.executor, lambda: len(p.got) == 1, timeout=5.0)
    assert camera_info_from_msg(p.got[0]).fx == 80
    node.destroy_node()

    # A camera with no camera_info: the first frame waits camera_info_wait, then the
    # intrinsics parameter serves it and every later frame at once.
    node = IngestNode(context=ros_context, namespace="bare",
                      parameter_overrides=[*overrides, Parameter("camera_info_wait", value=0.5)])
    p = peer(node, {k: (cls, "/bare/" + t) for k, (cls, t) in kinds.items()}, (CameraInfo, "/bare/frame/camera_info"))
    assert spin_until(p.executor, p.connected)
    for i in range(3):
        frame = dict(_frame(i, 10**9 + i * 33_000_000, None))
        for key in kinds:
            p.pubs[key].publish(frame[key])
    assert spin_until(p.executor, lambda: len(p.got) == 3, timeout=5.0)
    assert [camera_info_from_msg(m).fx for m in p.got] == [50.0] * 3
    node.destroy_node()
