"""The markers node: the tracked meshes and their contacts, in the camera frame, for robots and viewers.

Subscribes ``body/joint_states`` (the body encoding) and ``object/pose`` (PoseStamped).
For every body it publishes ``markers`` (visualization_msgs/MarkerArray; only while the topic
has a subscriber) with the body mesh
and, when the ``object`` parameter names the object's template and a pose comes for the same
stamp (a body waits for it: up to ``object_wait`` bodies), the object mesh and the contacts
as spheres; and then ``contacts``
(PointCloud2, the encoding of ``messages``): the body vertices within
``contact_distance`` of the object's surface (objects.contacts). Each output has the stamp
and frame_id of its body message; no TF is needed, the points are in the camera frame the
image came from.
"""
from __future__ import annotations

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState, PointCloud2
from visualization_msgs.msg import MarkerArray

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.nodes.messages import (MessageError, body_from_msg, contacts_to_msg, markers_to_msg,
                                           object_pose_from_msg, stamp_ns)
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.objects.contacts import CONTACT_M, find_contacts
from vistracker_ros.objects.surface import SurfaceDistance
from vistracker_ros.runtime import Group, PoseJoin

__all__ = ["MarkersNode"]


class MarkersNode(StageNode):
    def __init__(self, model=None, **kwargs) -> None:
        super().__init__("markers", **kwargs)
        from vistracker_ros.body import create_body_model
        from vistracker_ros.objects import load_template

        spec = self.param("object", "", "object category or mesh file to draw (empty: no object mesh)")
        self.contact_distance = self.param("contact_distance", CONTACT_M,
                                           "metres: a body vertex this near the object surface is in contact")
        body_model, body_path = self.body_model_choice()
        self.model = model or create_body_model(body_model, "fitting", body_path)
        self.faces = self.model.faces.numpy()
        self.parts = self.model.vertex_parts.numpy()
        self.template = load_template(spec) if spec else None
        self.surface = SurfaceDistance(self.template) if self.template is not None else None
        # A body waits for its object pose, which comes later (SIF-Net, then HVOP-Net's lag), and
        # goes without one once a later pose has come or object_wait bodies wait.
        self.object_wait = self.param("object_wait", 120, "bodies that wait for their object pose before the "
                                                          "oldest is drawn without it (0: draw at once)")
        self.poses = PoseJoin(0, max(self.object_wait, 1),
                              on_drop=lambda stamp, reason: self.reject("object/pose", stamp, reason),
                              on_missing=lambda stamp: self.stats.note("no object pose for the body"))
        self.subscribe(JointState, "body/joint_states", self._on_body, frames=True)
        self.subscribe(PoseStamped, "object/pose", self._on_object)
        self.pub = self.advertise(MarkerArray, "markers")
        self.pub_contacts = self.advertise(PointCloud2, "contacts")
        self.required_inputs = ["body/joint_states"]

    def finish(self) -> None:
        for group, pose in self.poses.flush():
            self._draw(group, pose)
        super().finish()

    def _on_object(self, msg: PoseStamped) -> None:
        if self.template is None:
            return  # nothing to draw it with
        stamp = stamp_ns(msg.header)
        try:
            pose = object_pose_from_msg(msg)
        except MessageError as exc:
            self.reject("object/pose", stamp, exc)
            return
        for group, found in self.poses.add_pose(stamp, pose):
            self._draw(group, found)

    def _on_body(self, msg: JointState) -> None:
        t0, stamp = self.now_s(), stamp_ns(msg.header)
        try:
            body = body_from_msg(msg, MAIN_JOINTS)
        except MessageError as exc:
            self.reject("body/joint_states", stamp, exc)
            return
        group = Group(stamp, {"body": body, "frame_id": msg.header.frame_id, "arrived": t0})
        for ready, pose in self.poses.add_frame(group, needs_pose=self.template is not None and self.object_wait > 0):
            self._draw(ready, pose)

    def _draw(self, group: Group, pose) -> None:
        stamp, body, frame = group.stamp_ns, group.items["body"], group.items["frame_id"]
        verts = self.model.posed_vertices(body)
        contacts = None
        if pose is not None:
            contacts = find_contacts(verts, self.parts, *pose, self.surface, self.contact_distance)
        # Built only while something draws them (RViz, a bag): 7 000 points a frame cost the node
        # more than its contacts, and a message no subscriber has matched goes nowhere anyway.
        if self.pub.get_subscription_count():
            obj = None if pose is None else (self.template.posed(*pose), self.template.faces)
            self.pub.publish(markers_to_msg(stamp, frame, body=(verts, self.faces), obj=obj,
                                            contacts=None if contacts is None else contacts.body_points))
        if contacts is not None:
            self.pub_contacts.publish(contacts_to_msg(contacts, stamp, frame))
        self.stats.processed += 1
        self.stats.latencies.append(self.now_s() - group.items["arrived"])
