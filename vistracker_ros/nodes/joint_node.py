"""The joint optimisation node: the final body and object from the prefit, SIF-Net and HVOP-Net.

Subscribes, all with the frames' stamps:
  ``body/joint_states_prefit``  sensor_msgs/JointState, the prefit's SMPL-T body
  ``object/visibility``         sensor_msgs/JointState, SIF-Net's visibility
  ``sifnet/points``             sensor_msgs/PointCloud2, SIF-Net's points (``messages``' encoding)
  ``object/pose_hvop``          geometry_msgs/PoseStamped, HVOP-Net's object pose
  ``frame/person_mask``, ``frame/object_mask``, ``frame/camera_info``  the ingest node's
A frame is its body, visibility, points, masks and camera (exact stamps, ``sync_queue`` per
input); HVOP-Net's pose joins it, and a frame goes without one (counted) once a later pose
came or ``sync_queue`` frames wait, as before the object was first seen.
Publishes, with each frame's stamp and frame_id, once the frame's window is final
(``window`` frames after it at most):
  ``body/joint_states``  the final body (the body encoding of ``messages``)
  ``body/pose``          its root joint
  ``object/pose``        the final object pose (template → camera); none before the object was seen
With ``object`` empty (no template to fit) HVOP-Net's poses pass through, with a warning.
Run it alone with ``vistracker node joint``.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.nodes.messages import (FRAME_DECODERS, MessageError, body_from_msg, body_root_to_msg, body_to_msg,
                                           object_pose_from_msg, object_pose_to_msg, sif_points_from_msg, stamp_ns,
                                           visibility_from_msg)
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.runtime import ApproximateSync, Group, PoseJoin

__all__ = ["JointNode"]

_TOPICS = {"points": "sifnet/points", "visibility": "object/visibility", "body": "body/joint_states_prefit",
           "person_mask": "frame/person_mask", "object_mask": "frame/object_mask", "camera_info": "frame/camera_info"}
POSE_TOPIC = "object/pose_hvop"
NO_TEMPLATE = "no object template (parameter object; vistracker run --object): HVOP-Net's poses pass through"


class JointNode(StageNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("joint", **kwargs)
        from vistracker_ros.joint_optimisation import ObjectStageConfig
        from vistracker_ros.joint_optimisation.run import (ONLINE_ITERATIONS, ONLINE_STRIDE, ONLINE_WINDOW,
                                                           JointStream)
        from vistracker_ros.objects import load_template

        spec = self.param("object", "", "object category or mesh file to fit (empty: HVOP-Net's poses pass through)")
        window, stride, iterations, seconds = self.window_parameters(ONLINE_WINDOW, ONLINE_STRIDE, ONLINE_ITERATIONS, 0.5)
        flush_after = self.param("flush_after", 1.0, "seconds without input after which pending frames go out")
        queue = self.param("sync_queue", 300, "messages per input waiting for their partners")
        pitch = self.param("camera_pitch", float("nan"), "the optical axis' angle below the horizon, degrees (a "
                           "robot's TF; NaN: fitted to the feet): the floor under the bodies, which an object no "
                           "one holds rests on")
        template = load_template(spec) if spec else None
        if template is None:
            self.get_logger().warning(NO_TEMPLATE)
        self.run_stage(lambda: JointStream(template, ObjectStageConfig(), window=window, stride=stride,
                                           iterations=iterations, max_update_seconds=seconds or None,
                                           pitch_deg=None if math.isnan(pitch) else pitch),
                       self._publish, flush_after=flush_after,
                       max_queue=self.param("max_queue", 256, "frames waiting for the optimisation before drops start"),
                       policy=self.param("drop_policy", "drop_oldest", "when the queue is full: drop_oldest or drop_newest"))
        self.sync = ApproximateSync(list(_TOPICS), 0, queue,
                                    on_drop=lambda name, stamp, reason: self.reject(_TOPICS[name], stamp, reason))
        self.poses = PoseJoin(0, queue, on_drop=lambda stamp, reason: self.reject(POSE_TOPIC, stamp, reason),
                              on_missing=lambda stamp: self.stats.note("no HVOP-Net pose for the frame"))
        for name, topic in _TOPICS.items():
            kind = {"points": PointCloud2, "camera_info": CameraInfo, "person_mask": Image,
                    "object_mask": Image}.get(name, JointState)
            # One per frame from SIF-Net, which runs once the frame's body came.
            self.subscribe(kind, topic, lambda m, name=name: self._on(name, m), frames=name == "points")
        self.subscribe(PoseStamped, POSE_TOPIC, self._on_pose)
        self.pub_joints = self.advertise(JointState, "body/joint_states")
        self.pub_root = self.advertise(PoseStamped, "body/pose")
        self.pub_object = self.advertise(PoseStamped, "object/pose")
        self.required_inputs, self.required_outputs = [*_TOPICS.values(), POSE_TOPIC], ["body/joint_states"]

    def queue_depth(self) -> int:
        return self.sync.pending() + self.poses.pending() + super().queue_depth()

    def finish(self) -> None:
        for group, pose in self.poses.flush():
            self._enqueue(group, pose)
        super().finish()

    def _on(self, name: str, msg) -> None:
        stamp = stamp_ns(msg.header)
        try:
            item = {**FRAME_DECODERS, "points": sif_points_from_msg, "visibility": visibility_from_msg,
                    "body": lambda m: body_from_msg(m, MAIN_JOINTS)}[name](msg)
        except MessageError as exc:
            self.reject(_TOPICS[name], stamp, exc)
            return
        for group in self.sync.add(name, stamp, (item, msg.header.frame_id)):
            for ready, pose in self.poses.add_frame(group, needs_pose=True):
                self._enqueue(ready, pose)

    def _on_pose(self, msg: PoseStamped) -> None:
        stamp = stamp_ns(msg.header)
        try:
            pose = object_pose_from_msg(msg)
        except MessageError as exc:
            self.reject(POSE_TOPIC, stamp, exc)
            return
        for group, found in self.poses.add_pose(stamp, pose):
            self._enqueue(group, found)

    def _enqueue(self, group: Group, pose) -> None:
        from vistracker_ros.joint_optimisation import FrameEvidence
        from vistracker_ros.joint_optimisation.evidence import MaskEvidence
        from vistracker_ros.joint_optimisation.run import JointInput

        items = {name: item for name, (item, _) in group.items.items()}
        person, obj = items["person_mask"], items["object_mask"]
        if person.shape != obj.shape:
            self.reject("frame/person_mask", group.stamp_ns, "mask size differs from the image",
                        f"person mask {person.shape[::-1]}, object mask {obj.shape[::-1]}")
            return
        p = items["points"]
        evidence = FrameEvidence(items["visibility"], p["object_points"], p["object_udf_h"], p["object_parts"],
                                 p["body_vertices"], p["body_udf_o"], p["body_parts"], MaskEvidence.of(obj, person),
                                 items["camera_info"])
        rot, transl = pose if pose is not None else (None, None)
        self.runner.submit(group.stamp_ns, group.items["points"][1], JointInput(items["body"], evidence, rot, transl))

    def _publish(self, stamp: int, frame_id: str, out) -> None:
        self.pub_joints.publish(body_to_msg(out.body, MAIN_JOINTS, stamp, frame_id))
        self.pub_root.publish(body_root_to_msg(out.body, stamp, frame_id))
        if out.rotation is not None:
            self.pub_object.publish(object_pose_to_msg(out.rotation, out.translation, stamp, frame_id))
