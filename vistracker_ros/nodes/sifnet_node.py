"""The SIF-Net node: the object's pose, visibility and contacts per frame, from the image and SMPL-T.

Subscribes the ingest node's ``frame/image``, ``frame/camera_info``, ``frame/person_mask``,
``frame/object_mask`` and the prefit's ``body/joint_states_prefit``. A frame waits for its body
(the prefit publishes a window later) in a bounded queue of ``max_waiting`` frames; one that
waits longer is dropped and counted ("queue full"), as is one whose body never comes.
Publishes, with each frame's stamp and frame_id:
  ``object/pose_raw``    geometry_msgs/PoseStamped, the per-frame object pose (template → camera);
                         none for a frame whose object mask is empty
  ``object/visibility``  sensor_msgs/JointState, the predicted visibility (0: mask empty)
  ``contacts_raw``       sensor_msgs/PointCloud2, the contact pairs SIF-Net predicts (the markers
                         node's ``contacts`` encoding; ``contacts`` itself holds the contacts of the
                         tracked poses)
  ``sifnet/points``      sensor_msgs/PointCloud2, the points on the object it found and the SMPL-T
                         vertices, with their predicted distances and parts (what the joint
                         optimisation fits to; ``messages``' SIF-Net points encoding)
Run it alone with ``vistracker node sifnet``.
"""
from __future__ import annotations

import math
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.nodes.messages import (FRAME_DECODERS, MessageError, body_from_msg, contacts_to_msg,
                                           object_pose_to_msg, sif_points_to_msg, stamp_ns, visibility_to_msg)
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.runtime import ApproximateSync, Group

__all__ = ["SifNetNode"]

NO_OBJECT = "object mask empty: visibility 0, no pose"
_TOPICS = {"image": "frame/image", "camera_info": "frame/camera_info", "person_mask": "frame/person_mask",
           "object_mask": "frame/object_mask", "body": "body/joint_states_prefit"}


class SifNetNode(StageNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("sifnet", **kwargs)
        from vistracker_ros.body import create_body_model
        from vistracker_ros.objects import load_template
        from vistracker_ros.sifnet import SIFNET_PATH, SifNetPredictor, load_sifnet
        from vistracker_ros.sifnet.predict import SEARCH_KEEP, SEARCH_POINTS, SEARCH_STEPS, SifNetStream

        weights = self.param("weights", "", "SIF-Net weights file (empty: the packaged ones)")
        points = self.param("points", SEARCH_POINTS, "query points the surface search starts from")
        keep = self.param("keep", SEARCH_KEEP, "of them, the ones nearest the object that are moved onto it")
        steps = self.param("steps", SEARCH_STEPS, "surface search steps")
        max_waiting = self.param("max_waiting", 160, "frames waiting for their SMPL-T body before drops start")
        spec = self.param("object", "", "object category or mesh file, whose symmetry the points' rotations are "
                                        "averaged over (empty: as an object without one)")
        symmetry = load_template(spec).symmetry if spec else None
        pitch = self.param("camera_pitch", float("nan"), "the optical axis' angle below the horizon, degrees (a "
                           "robot's TF; NaN: fitted to the feet): the floor under the bodies, for weights trained "
                           "with --floor")
        pitch = None if math.isnan(pitch) else pitch
        body_model, body_path = self.body_model_choice()
        model = create_body_model(body_model, "fitting", body_path)
        predictor = SifNetPredictor(load_sifnet(Path(weights) if weights else SIFNET_PATH), model, points=points,
                                    keep=keep, steps=steps)
        self.run_stage(lambda: SifNetStream(predictor, symmetry, pitch), self._publish, flush_after=0.0,
                       max_queue=self.param("max_queue", 64, "frames waiting for the network before drops start"),
                       policy=self.param("drop_policy", "drop_oldest", "when the queue is full: drop_oldest or drop_newest"))
        self.sync = ApproximateSync(list(_TOPICS), 0, max_waiting,
                                    on_drop=lambda name, stamp, reason: self.reject(_TOPICS[name], stamp, reason))
        for name, topic in _TOPICS.items():
            kind = {"camera_info": CameraInfo, "body": JointState}.get(name, Image)
            # A frame counts as received with its last input to come: the prefit's body, a window late.
            self.subscribe(kind, topic, lambda m, name=name: self._on(name, m), frames=name == "body")
        self.pub_pose = self.advertise(PoseStamped, "object/pose_raw")
        self.pub_vis = self.advertise(JointState, "object/visibility")
        self.pub_contacts = self.advertise(PointCloud2, "contacts_raw")
        self.pub_points = self.advertise(PointCloud2, "sifnet/points")
        self.body_parts = model.vertex_parts.numpy()
        self.required_inputs, self.required_outputs = list(_TOPICS.values()), ["object/visibility"]

    def queue_depth(self) -> int:
        return self.sync.pending() + super().queue_depth()

    def _on(self, name: str, msg) -> None:
        stamp = stamp_ns(msg.header)
        try:
            item = {**FRAME_DECODERS, "body": lambda m: body_from_msg(m, MAIN_JOINTS)}[name](msg)
        except MessageError as exc:
            self.reject(_TOPICS[name], stamp, exc)
            return
        for group in self.sync.add(name, stamp, (item, msg.header.frame_id)):
            self._enqueue(group)

    def _enqueue(self, group: Group) -> None:
        (image, frame_id), (person, _), (obj, _) = (group.items[n] for n in ("image", "person_mask", "object_mask"))
        if person.shape != image.shape[:2] or obj.shape != image.shape[:2]:
            self.reject("frame/person_mask", group.stamp_ns, "mask size differs from the image",
                        f"masks {person.shape[::-1]} / {obj.shape[::-1]}, the image {image.shape[1::-1]}")
            return
        frame = {"image": image, "person_mask": person, "object_mask": obj, "k": group.items["camera_info"][0]}
        self.runner.submit(group.stamp_ns, frame_id, (frame, group.items["body"][0]))

    def _publish(self, stamp: int, frame_id: str, out) -> None:
        if out.rotation is not None:
            self.pub_pose.publish(object_pose_to_msg(out.rotation, out.translation, stamp, frame_id))
        else:
            n = self.stats.note(NO_OBJECT)
            if n == 1 or n % 100 == 0:
                self.get_logger().warning(f"frame at stamp {stamp * 1e-9:.6f}: {NO_OBJECT} ({n} frames so far)")
        self.pub_points.publish(sif_points_to_msg(out, self.body_parts, stamp, frame_id))
        self.pub_vis.publish(visibility_to_msg(out.visibility, stamp, frame_id))
        if out.contacts is not None:
            self.pub_contacts.publish(contacts_to_msg(out.contacts, stamp, frame_id))
