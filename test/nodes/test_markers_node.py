"""The markers node in a real rclpy graph: contacts between the body and an object placed
against it, an empty cloud when the object is away, and a bad object pose reported while
the body still comes out."""
from __future__ import annotations

import numpy as np
import torch
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, PointCloud2
from visualization_msgs.msg import MarkerArray

from vistracker_ros.body import MAIN_JOINTS, BodyParams
from vistracker_ros.body.parts import PART_NAMES
from vistracker_ros.nodes.markers_node import MarkersNode
from vistracker_ros.nodes.messages import body_to_msg, contacts_from_msg, object_pose_to_msg, stamp_ns
from vistracker_ros.objects import load_template


def test_contacts_follow_the_object_against_the_body(ros_context, spin_until, peer, anny_fitting):
    node = MarkersNode(model=anny_fitting, context=ros_context, parameter_overrides=[
        Parameter("object", value="boxsmall"), Parameter("reliable_input", value=True),
        Parameter("diagnostics_period", value=0.2)])
    p = peer(node, {"body": (JointState, "body/joint_states"), "object": (PoseStamped, "object/pose")},
             (PointCloud2, "contacts"))
    markers = []
    p.node.create_subscription(MarkerArray, "markers", markers.append, 10)
    assert spin_until(p.executor, p.connected)

    body = {"global_orient": np.array([np.pi, 0.0, 0.0]), "body_pose": np.zeros((len(MAIN_JOINTS), 3)),
            "transl": np.array([0.0, 0.0, 3.0]), "shape": np.full(anny_fitting.shape_dim, 0.5)}
    with torch.no_grad():
        verts = anny_fitting(BodyParams.from_numpy({k: v[None] for k, v in body.items()})).vertices[0].numpy()
    tip = int(np.argmax(verts[:, 0]))             # the outermost vertex on +x: a hand
    half = np.ptp(load_template("boxsmall").vertices, axis=0) / 2
    touching = verts[tip] + [half[0] + 0.005, 0.0, 0.0]   # a box face 5 mm beyond it
    stamps = [10**9 + i * 33_333_333 for i in range(4)]
    poses = {stamps[0]: touching, stamps[1]: touching + [1.0, 0.0, 0.0], stamps[3]: touching}
    for stamp in stamps:
        if stamp in poses:
            msg = object_pose_to_msg(np.eye(3), poses[stamp], stamp, "camera")
            if stamp == stamps[3]:
                msg.pose.orientation.w = 3.0    # not a unit quaternion
            p.pubs["object"].publish(msg)
            p.executor.spin_once(timeout_sec=0.01)
        p.pubs["body"].publish(body_to_msg(body, MAIN_JOINTS, stamp, "camera"))
        p.executor.spin_once(timeout_sec=0.01)

    # The last two bodies wait for object poses that never come (none; a bad one) until the stream ends.
    assert spin_until(p.executor, lambda: len(markers) == 2 and len(p.got) == 2, timeout=15.0), (len(markers), len(p.got))
    assert spin_until(p.executor, lambda: node.stats.received == 4, timeout=5.0)
    node.finish()
    assert spin_until(p.executor, lambda: len(markers) == 4, timeout=5.0), len(markers)
    assert [stamp_ns(m.header) for m in p.got] == stamps[:2]
    assert all(m.header.frame_id == "camera" for m in p.got)
    near, away = (contacts_from_msg(m) for m in p.got)
    assert len(near["parts"]) > 0 and len(away["parts"]) == 0
    assert PART_NAMES[int(anny_fitting.vertex_parts[tip])] in {PART_NAMES[i] for i in near["parts"]}
    assert np.abs(near["distances"]).max() < 0.02
    # The paired object points lie on the box face, the body points are the mesh's own vertices.
    np.testing.assert_allclose(near["object_points"][:, 0], touching[0] - half[0], atol=2e-3)
    assert np.linalg.norm(near["body_points"][:, None] - verts[None], axis=-1).min(1).max() < 1e-5
    # Every body came out as markers; the contact spheres only where there were contacts.
    spheres = [next(k for k in m.markers if k.ns == "contacts") for m in markers]
    assert [len(s.points) for s in spheres] == [len(near["parts"]), 0, 0, 0]
    node.publish_diagnostics()  # a report after finish(): an earlier one may still be on its way
    assert spin_until(p.executor, lambda: p.latest().get("dropped: malformed object pose") == "1"
                      and p.latest().get("noted: no object pose for the body") == "2", timeout=5.0), p.latest()
    node.destroy_node()


def test_a_window_of_bodies_published_at_once_reaches_the_markers_node_whole(ros_context, spin_until, peer,
                                                                              anny_fitting):
    """The prefit publishes a whole window at once: with its default parameters the markers node
    takes all of it (the shallow best-effort queue it once had kept 7 of 40)."""
    node = MarkersNode(model=anny_fitting, context=ros_context,
                       parameter_overrides=[Parameter("diagnostics_period", value=0.2)])
    p = peer(node, {"body": (JointState, "body/joint_states")}, (MarkerArray, "markers"))
    assert spin_until(p.executor, p.connected)
    body = {"global_orient": np.array([np.pi, 0.0, 0.0]), "body_pose": np.zeros((len(MAIN_JOINTS), 3)),
            "transl": np.array([0.0, 0.0, 3.0]), "shape": np.full(anny_fitting.shape_dim, 0.5)}
    stamps = [10**9 + i * 33_333_333 for i in range(64)]
    for stamp in stamps:  # no spinning in between: one burst
        p.pubs["body"].publish(body_to_msg(body, MAIN_JOINTS, stamp, "camera"))
    assert spin_until(p.executor, lambda: len(p.got) == len(stamps), timeout=60.0), len(p.got)
    assert [stamp_ns(m.markers[0].header) for m in p.got] == stamps
    assert spin_until(p.executor, lambda: p.latest().get("processed") == "64", timeout=5.0)
    values = p.latest()
    assert values["received on /body/joint_states"] == "64" and values["published on /markers"] == "64"
    assert values["dropped"] == "0"
    node.destroy_node()


def test_without_a_markers_subscriber_the_contacts_still_come_and_no_markers_are_built(ros_context, spin_until,
                                                                                       peer, anny_fitting):
    node = MarkersNode(model=anny_fitting, context=ros_context, parameter_overrides=[
        Parameter("object", value="boxsmall"), Parameter("reliable_input", value=True),
        Parameter("diagnostics_period", value=0.2)])
    p = peer(node, {"body": (JointState, "body/joint_states"), "object": (PoseStamped, "object/pose")},
             (PointCloud2, "contacts"))
    assert spin_until(p.executor, p.connected)
    body = {"global_orient": np.array([np.pi, 0.0, 0.0]), "body_pose": np.zeros((len(MAIN_JOINTS), 3)),
            "transl": np.array([0.0, 0.0, 3.0]), "shape": np.full(anny_fitting.shape_dim, 0.5)}
    stamps = [10**9 + i * 33_333_333 for i in range(3)]
    for stamp in stamps:
        p.pubs["object"].publish(object_pose_to_msg(np.eye(3), np.array([0.0, 0.0, 3.0]), stamp, "camera"))
        p.executor.spin_once(timeout_sec=0.01)
        p.pubs["body"].publish(body_to_msg(body, MAIN_JOINTS, stamp, "camera"))
        p.executor.spin_once(timeout_sec=0.01)
    assert spin_until(p.executor, lambda: len(p.got) == 3, timeout=10.0), len(p.got)
    assert [stamp_ns(m.header) for m in p.got] == stamps
    assert len(contacts_from_msg(p.got[0])["parts"]) > 0   # the box at the body's root
    assert node.pub.count == 0 and node.stats.processed == 3
    node.destroy_node()
