"""The joint optimisation node in a real rclpy graph: one final body per frame with its stamp, the
object pose once HVOP-Net has one, fitted towards the truth, and a bad message reported on
/diagnostics with its frame lost, not the node."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.joint_optimisation.object_stage import template_samples
from vistracker_ros.nodes.joint_node import JointNode
from vistracker_ros.nodes.messages import (body_to_msg, camera_info_to_msg, mask_to_msg, object_pose_to_msg,
                                           sif_points_to_msg, visibility_to_msg)
from vistracker_ros.objects import load_template


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_joint_node_publishes_every_frame_and_fits_the_object(ros_context, spin_until, peer, generated):
    seq = BehaveSequence(generated[0])
    gt = seq.ground_truth()
    n, no_pose, bad = 12, (0, 1), 5
    node = JointNode(context=ros_context, parameter_overrides=[
        Parameter("object", value=seq.object_category), Parameter("window", value=8), Parameter("stride", value=4),
        Parameter("iterations", value=30), Parameter("max_update_seconds", value=0.0),
        Parameter("flush_after", value=0.5), Parameter("reliable_input", value=True),
        Parameter("input_depth", value=100), Parameter("diagnostics_period", value=0.2)])
    topics = {"points": (PointCloud2, "sifnet/points"), "vis": (JointState, "object/visibility"),
              "body": (JointState, "body/joint_states_prefit"), "person": (Image, "frame/person_mask"),
              "object": (Image, "frame/object_mask"), "info": (CameraInfo, "frame/camera_info"),
              "pose": (PoseStamped, "object/pose_hvop")}
    p = peer(node, topics, (JointState, "body/joint_states"))
    poses: list = []
    from vistracker_ros.nodes.stage import RELIABLE

    p.node.create_subscription(PoseStamped, "object/pose", poses.append, RELIABLE)
    assert spin_until(p.executor, p.connected)

    template = load_template(seq.object_category)
    samples = template_samples(template, 400, seed=1)
    rng = np.random.default_rng(0)
    start = {}
    stamps = []
    for i in range(n):
        f, g = seq.frame(i), gt.frames[i]
        stamps.append(f.stamp_ns)
        pts = samples[rng.choice(len(samples), 150, replace=False)] @ g.object_rotation.T + g.object_translation
        sif = SimpleNamespace(object_points=pts, object_udf_h=np.full(150, 0.3), object_parts=np.zeros(150, int),
                              human_points=np.zeros((0, 3)), human_udf_o=np.zeros(0))
        cloud = sif_points_to_msg(sif, np.zeros(0, int), f.stamp_ns, "camera")
        if i == bad:
            cloud.data = bytes(len(cloud.data) - 4)   # truncated
        msgs = [("person", mask_to_msg(f.person_mask, f.stamp_ns, "camera")),
                ("object", mask_to_msg(f.object_mask, f.stamp_ns, "camera")),
                ("info", camera_info_to_msg(seq.intrinsics, f.stamp_ns, "camera")),
                ("body", body_to_msg(g.body, MAIN_JOINTS, f.stamp_ns, "camera")),
                ("points", cloud), ("vis", visibility_to_msg(g.object_visibility, f.stamp_ns, "camera"))]
        if i not in no_pose:   # HVOP-Net's pose: the truth 8° and 5 cm off
            r = g.object_rotation @ Rotation.from_rotvec(rng.normal(0, 0.08, 3)).as_matrix()
            t = g.object_translation + rng.normal(0, 0.03, 3)
            start[f.stamp_ns] = t
            msgs.append(("pose", object_pose_to_msg(r, t, f.stamp_ns, "camera")))
        for key, msg in msgs:
            p.pubs[key].publish(msg)
            p.executor.spin_once(timeout_sec=0.005)

    want = [s for i, s in enumerate(stamps) if i != bad]
    assert spin_until(p.executor, lambda: len(p.got) == len(want), timeout=60.0), (len(p.got), node.stats.dropped)
    assert [_stamp(m) for m in p.got] == want and all(m.header.frame_id == "camera" for m in p.got)
    with_pose = [s for i, s in enumerate(stamps) if i != bad and i not in no_pose]
    assert spin_until(p.executor, lambda: len(poses) == len(with_pose), timeout=5.0)
    assert [_stamp(m) for m in poses] == with_pose
    truth = {s: gt.frames[i].object_translation for i, s in enumerate(stamps)}
    got = {_stamp(m): np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]) for m in poses}
    before = np.mean([np.linalg.norm(start[s] - truth[s]) for s in with_pose])
    after = np.mean([np.linalg.norm(got[s] - truth[s]) for s in with_pose])
    assert after < 0.5 * before, (after, before)
    assert spin_until(p.executor, lambda: p.latest().get("processed") == str(len(want)), timeout=5.0)
    values = p.latest()
    assert values["dropped: malformed SIF-Net points"] == "1"
    assert values["noted: no HVOP-Net pose for the frame"] == str(len(no_pose))
    node.destroy_node()
