"""The markers node: the tracked meshes as a MarkerArray in the camera frame, for RViz and Foxglove.

Subscribes ``body/joint_states`` (the body encoding) and ``object/pose`` (PoseStamped);
publishes ``markers`` (visualization_msgs/MarkerArray) with the body mesh, the object mesh
(when the ``object`` parameter names a template) and contacts, each with the stamp and
frame_id of the body message it belongs to. No TF is needed: the points are in the camera
frame the image came from.
"""
from __future__ import annotations

import numpy as np
import torch
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from vistracker_ros.body import MAIN_JOINTS, BodyParams
from vistracker_ros.nodes.messages import (MessageError, body_from_msg, markers_to_msg, object_pose_from_msg,
                                           stamp_ns)
from vistracker_ros.nodes.stage import StageNode

__all__ = ["MarkersNode"]


class MarkersNode(StageNode):
    def __init__(self, model=None, **kwargs) -> None:
        super().__init__("markers", **kwargs)
        from vistracker_ros.body import create_body_model
        from vistracker_ros.objects import load_template

        spec = self.param("object", "", "object category or mesh file to draw (empty: no object mesh)")
        self.model = model or create_body_model("anny", "fitting")
        self.faces = self.model.faces.numpy()
        self.template = load_template(spec) if spec else None
        self.object_pose: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.create_subscription(JointState, "body/joint_states", self._on_body, self.input_qos)
        self.create_subscription(PoseStamped, "object/pose", self._on_object, self.input_qos)
        self.pub = self.create_publisher(MarkerArray, "markers", self.output_qos)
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
        obj = None
        pose = self.object_pose.pop(stamp, None)
        if pose is not None and self.template is not None:
            obj = (self.template.posed(*pose), self.template.faces)
        self.pub.publish(markers_to_msg(stamp, msg.header.frame_id, body=(verts, self.faces), obj=obj))
        self.stats.processed += 1
        self.stats.latencies.append(self.now_s() - t0)
