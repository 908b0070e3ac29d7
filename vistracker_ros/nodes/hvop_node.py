"""The HVOP-Net infill node: object poses under occlusion from SMPL-T bodies and visibility.

Subscribes (relative names, so a namespace moves them):
  ``body/joint_states_prefit``  sensor_msgs/JointState, the prefit's body (the encoding of ``messages``)
  ``object/pose_raw``     geometry_msgs/PoseStamped, per-frame object poses
  ``object/visibility``   sensor_msgs/JointState, the object's visibility
A frame is its body and visibility; its pose joins them by stamp. A visibility of 0 comes
without a pose (SIF-Net saw no object): the frame counts as occluded. A frame with a
visibility above 0 waits for its pose, and goes on as occluded (counted) once a later pose
has arrived or ``sync_queue`` frames wait.
Publishes ``object/pose_hvop`` (PoseStamped) with each input's stamp and frame_id, ``lag``
frames after it arrived; after ``flush_after`` seconds without input the rest follows.
Run it alone with ``vistracker node hvop``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, load_hvop
from vistracker_ros.hvop.online import HvopInput, SlidingInfill
from vistracker_ros.nodes.messages import (MessageError, body_from_msg, object_pose_from_msg, object_pose_to_msg,
                                           stamp_ns, visibility_from_msg)
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.objects import load_template
from vistracker_ros.runtime import ApproximateSync, Group, PoseJoin
from vistracker_ros.smoothnet import load_smoothnet

__all__ = ["HvopNode"]


class HvopNode(StageNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("hvop", **kwargs)
        lag = self.param("lag", 30, "frames an output waits for the frames after it")
        every = self.param("every", 10, "run the network once per this many new frames")
        window = self.param("window", 180, "frames the network sees (its clip length)")
        threshold = self.param("occluded_below", 0.5, "visibility under which a frame is occluded")
        weights = self.param("weights", "", "HVOP-Net weights file (empty: the packaged ones)")
        smooth = self.param("smooth_input", True, "SmoothNet over the input rotations first (the paper's choice)")
        slop = self.param("slop", 0.0, "seconds by which the three inputs' stamps may differ")
        flush_after = self.param("flush_after", 1.0, "seconds without input after which pending frames go out")
        spec = self.param("object", "", "object category or mesh file, within whose symmetry class the input "
                                        "rotations are made one continuous motion (empty: as an object without one)")
        symmetry = load_template(spec).symmetry if spec else None
        infill = HVOPInfill(load_hvop(Path(weights) if weights else HVOP_PATH),
                            load_smoothnet() if smooth else None, clip=window, threshold=threshold)
        self.run_stage(lambda: SlidingInfill(infill, lag=lag, every=every, symmetry=symmetry), self._publish,
                       flush_after=flush_after)
        # Bodies come a window after their frame, SIF-Net's visibility later still (its queue): room for both.
        queue = self.param("sync_queue", 300, "messages per input waiting for their partners")
        self.sync = ApproximateSync(["visibility", "body"], int(slop * 1e9), queue,
                                    on_drop=lambda name, stamp, reason: self.reject(self._topics[name], stamp, reason))
        self.poses = PoseJoin(int(slop * 1e9), queue,
                              on_drop=lambda stamp, reason: self.reject("object/pose_raw", stamp, reason),
                              on_missing=lambda stamp: self.stats.note("no object pose for a visible frame: occluded"))
        self._topics = {"object": "object/pose_raw", "visibility": "object/visibility", "body": "body/joint_states_prefit"}
        self.subscribe(PoseStamped, "object/pose_raw", lambda m: self._on("object", m))
        self.subscribe(JointState, "object/visibility", lambda m: self._on("visibility", m),
                       frames=True)  # one per frame, the last of a frame's inputs from SIF-Net
        self.subscribe(JointState, "body/joint_states_prefit", lambda m: self._on("body", m))
        self.pub = self.advertise(PoseStamped, "object/pose_hvop")
        self.required_inputs = list(self._topics.values())

    def queue_depth(self) -> int:
        return self.sync.pending() + self.poses.pending() + super().queue_depth()

    def finish(self) -> None:
        for group, pose in self.poses.flush():
            self._process(group, pose)
        super().finish()

    def _on(self, name: str, msg) -> None:
        stamp = stamp_ns(msg.header)
        try:
            item = {"object": object_pose_from_msg, "visibility": visibility_from_msg,
                    "body": lambda m: body_from_msg(m, MAIN_JOINTS)}[name](msg)
        except MessageError as exc:
            self.reject(self._topics[name], stamp, exc)
            return
        if name == "object":
            ready = self.poses.add_pose(stamp, item)
        else:
            ready = [r for group in self.sync.add(name, stamp, (item, msg.header.frame_id))
                     for r in self.poses.add_frame(group, needs_pose=group.items["visibility"][0] > 0)]
        for group, pose in ready:
            self._process(group, pose)

    def _process(self, group: Group, pose) -> None:
        rot, transl = pose if pose is not None else (None, None)
        vis, frame_id = group.items["visibility"]
        body, _ = group.items["body"]
        aa = np.concatenate([body["global_orient"][None], body["body_pose"]])
        self.runner.submit(group.stamp_ns, frame_id, HvopInput(Rotation.from_rotvec(aa).as_matrix(), body["transl"],
                                                               rot, transl, vis))

    def _publish(self, stamp: int, frame_id: str, frame) -> None:
        self.pub.publish(object_pose_to_msg(frame.rotation, frame.translation, stamp, frame_id))

