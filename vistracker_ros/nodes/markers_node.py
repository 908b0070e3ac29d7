"""The markers node: the tracked meshes and their contacts, in the camera frame, for robots and viewers.

Subscribes ``body/joint_states`` (the body encoding) and ``object/pose`` (PoseStamped).
For every body it publishes ``markers`` (visualization_msgs/MarkerArray) with the body mesh
and, when an object pose came for the same stamp and the ``object`` parameter names its
template, the object mesh and the contacts as spheres; and then ``contacts``
(PointCloud2, the encoding of ``messages``): the body vertices within
``contact_distance`` of the object's surface (objects.contacts). Each output has the stamp
and frame_id of its body message; no TF is needed, the points are in the camera frame the
image came from.
"""
from __future__ import annotations

import numpy as np
import torch
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState, PointCloud2
from visualization_msgs.msg import MarkerArray

from vistracker_ros.body import MAIN_JOINTS, BodyParams
from vistracker_ros.nodes.messages import (MessageError, body_from_msg, contacts_to_msg, markers_to_msg,
                                           object_pose_from_msg, stamp_ns)
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.objects.contacts import CONTACT_M, find_contacts
from vistracker_ros.objects.surface import SurfaceDistance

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
        self.object_pose: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.create_subscription(JointState, "body/joint_states", self._on_body, self.input_qos)
        self.create_subscription(PoseStamped, "object/pose", self._on_object, self.input_qos)
        self.pub = self.create_publisher(MarkerArray, "markers", self.output_qos)
        self.pub_contacts = self.create_publisher(PointCloud2, "contacts", self.output_qos)
        self.required_inputs = ["body/joint_states"]

    def _on_object(self, msg: PoseStamped) -> None:
        try:
            self.object_pose[stamp_ns(msg.header)] = object_pose_from_msg(msg)
        except MessageError as exc:
            self.reject("object/pose", stamp_ns(msg.header), str(exc))
        while len(self.object_pose) > 512:  # object poses whose body never came
            self.object_pose.pop(next(iter(self.object_pose)))

    def _on_body(self, msg: JointState) -> None:
        t0, stamp = self.now_s(), stamp_ns(msg.header)
        self.stats.received += 1
        try:
            body = body_from_msg(msg, MAIN_JOINTS)
        except MessageError as exc:
            self.reject("body/joint_states", stamp, str(exc))
            return
        with torch.no_grad():
            verts = self.model(BodyParams.from_numpy({k: v[None] for k, v in body.items()})).vertices[0].numpy()
        obj = contacts = None
        pose = self.object_pose.pop(stamp, None)
        if pose is not None and self.template is not None:
            obj = (self.template.posed(*pose), self.template.faces)
            contacts = find_contacts(verts, self.parts, *pose, self.surface, self.contact_distance)
        frame = msg.header.frame_id
        self.pub.publish(markers_to_msg(stamp, frame, body=(verts, self.faces), obj=obj,
                                        contacts=None if contacts is None else contacts.body_points))
        if contacts is not None:
            self.pub_contacts.publish(contacts_to_msg(contacts, stamp, frame))
        self.stats.processed += 1
        self.stats.latencies.append(self.now_s() - t0)
