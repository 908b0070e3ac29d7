"""The HVOP-Net node in a real rclpy graph: one output per valid input frame, with its stamp
and frame_id, and bad messages reported on /diagnostics without stopping the node."""
from __future__ import annotations

import math

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.hvop import HVOPNet
from vistracker_ros.nodes.hvop_node import HvopNode
from vistracker_ros.nodes.messages import body_to_msg, object_pose_to_msg, visibility_to_msg


def test_hvop_node_keeps_stamps_and_survives_bad_messages(ros_context, spin_until, tmp_path, peer):
    torch.manual_seed(0)
    weights = tmp_path / "hvop.pt"
    HVOPNet(body_dim=(1 + len(MAIN_JOINTS)) * 6 + 3).save(weights)
    node = HvopNode(context=ros_context, parameter_overrides=[
        Parameter("weights", value=str(weights)), Parameter("lag", value=6), Parameter("every", value=3),
        Parameter("flush_after", value=0.3), Parameter("reliable_input", value=True), Parameter("input_depth", value=100),
        Parameter("diagnostics_period", value=0.2)])
    p = peer(node, {"pose": (PoseStamped, "object/pose_raw"), "vis": (JointState, "object/visibility"),
                    "body": (JointState, "body/joint_states_prefit")}, (PoseStamped, "object/pose_hvop"))
    executor, pubs, got, diags = p.executor, p.pubs, p.got, p.diags
    assert spin_until(executor, p.connected)

    rng = np.random.default_rng(0)
    good = []
    for i in range(30):
        stamp = 1_000_000_000 + i * 33_333_333
        body = {"global_orient": rng.normal(0, 0.3, 3), "body_pose": rng.normal(0, 0.1, (len(MAIN_JOINTS), 3)),
                "transl": np.array([0.0, 0.0, 3.0]), "shape": np.full(6, 0.5)}
        vis = float(rng.random())
        bad = i in (7, 19)
        if i == 7:
            vis = 1.5  # out of range
        body_msg = body_to_msg(body, MAIN_JOINTS, stamp, "camera")
        if i == 19:
            body_msg.position[4] = math.nan
        pose_msg = object_pose_to_msg(Rotation.random(random_state=i).as_matrix(), [0, 0, 2.5], stamp, "camera")
        for pub, msg in ((pubs["pose"], pose_msg), (pubs["vis"], visibility_to_msg(vis, stamp, "camera")),
                         (pubs["body"], body_msg)):
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.005)
        if not bad:
            good.append(stamp)

    assert spin_until(executor, lambda: len(got) == len(good), timeout=15.0), (len(got), len(good), node.stats.dropped)
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got] == good
    assert all(m.header.frame_id == "camera" for m in got)
    assert any(s.level == DiagnosticStatus.WARN for d in diags for s in d.status)
    assert spin_until(executor, lambda: p.latest().get("processed") == str(len(good)), timeout=5.0)
    values = p.latest()
    assert values["received"] == "30"
    # Fixed reasons per message; each bad frame counts once, its healthy partners with it.
    assert values["dropped: malformed visibility"] == "1" and values["dropped: malformed body"] == "1"
    assert values["dropped"] == "2"
    node.destroy_node()
