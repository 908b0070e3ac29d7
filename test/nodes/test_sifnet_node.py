"""The SIF-Net node in a real rclpy graph: outputs carry the frames' stamps; a frame waits for its
body; an empty object mask gives visibility 0 and no pose (noted); a frame whose body never
comes is dropped and counted."""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, JointState

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.nodes.messages import body_to_msg, camera_info_to_msg, image_to_msg, mask_to_msg
from vistracker_ros.nodes.sifnet_node import NO_OBJECT, SifNetNode
from vistracker_ros.nodes.stage import RELIABLE


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_sifnet_node_waits_for_bodies_and_reports_frames_without_an_object(ros_context, spin_until, peer, tiny_sifnet,
                                                                           generated):
    weights, *_ = tiny_sifnet
    seq = BehaveSequence(generated[0])
    gt = seq.ground_truth()
    node = SifNetNode(context=ros_context, parameter_overrides=[
        Parameter("weights", value=str(weights)), Parameter("points", value=600), Parameter("keep", value=100),
        Parameter("reliable_input", value=True), Parameter("input_depth", value=50),
        Parameter("diagnostics_period", value=0.2)])
    topics = {"image": (Image, "frame/image"), "info": (CameraInfo, "frame/camera_info"),
              "person": (Image, "frame/person_mask"), "object": (Image, "frame/object_mask"),
              "body": (JointState, "body/joint_states_prefit")}
    p = peer(node, topics, (JointState, "object/visibility"))
    poses: list = []
    p.node.create_subscription(PoseStamped, "object/pose_raw", poses.append, RELIABLE)
    assert spin_until(p.executor, p.connected)

    frames = [seq.frame(i) for i in range(6)]
    for i, f in enumerate(frames):
        obj = np.zeros_like(f.object_mask) if i == 4 else f.object_mask
        for key, msg in (("image", image_to_msg(f.image, f.stamp_ns, "camera")),
                         ("info", camera_info_to_msg(seq.intrinsics, f.stamp_ns, "camera")),
                         ("person", mask_to_msg(f.person_mask, f.stamp_ns, "camera")),
                         ("object", mask_to_msg(obj, f.stamp_ns, "camera"))):
            p.pubs[key].publish(msg)
            p.executor.spin_once(timeout_sec=0.005)
    # The bodies come later, as the prefit's do; frame 2's never comes.
    for i, f in enumerate(frames):
        if i != 2:
            p.pubs["body"].publish(body_to_msg(gt.frames[i].body, MAIN_JOINTS, f.stamp_ns, "camera"))
            p.executor.spin_once(timeout_sec=0.005)

    want = [f.stamp_ns for i, f in enumerate(frames) if i != 2]
    assert spin_until(p.executor, lambda: len(p.got) == len(want), timeout=30.0), (len(p.got), node.stats.dropped)
    assert [_stamp(m) for m in p.got] == want and all(m.header.frame_id == "camera" for m in p.got)
    vis = {_stamp(m): m.position[0] for m in p.got}
    assert vis[frames[4].stamp_ns] == 0.0
    assert spin_until(p.executor, lambda: len(poses) == len(want) - 1, timeout=5.0)
    assert [_stamp(m) for m in poses] == [s for s in want if s != frames[4].stamp_ns]
    assert spin_until(p.executor, lambda: p.latest().get("processed") == str(len(want)), timeout=5.0)
    values = p.latest()
    assert values[f"noted: {NO_OBJECT}"] == "1"
    assert values["dropped: no match within slop"] == "4" and values["dropped"] == "1"  # frame 2's four inputs
    node.destroy_node()
