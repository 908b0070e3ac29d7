"""The SMPL-T prefit node: the windowed fit of Eq. 1 on the stream of checked frames.

Subscribes ``frame/keypoints`` and ``frame/camera_info`` (the ingest node's outputs, one
stamp per frame), and with ``silhouette`` > 0 (the person-mask term's weight) also
``frame/person_mask`` and ``frame/object_mask``. Publishes, per frame and with its stamp and frame_id, ``window`` frames
after it arrived (or ``flush_after`` seconds after the input stops), through the body SmoothNet
where ``smooth`` is on:
  ``body/joint_states_prefit``  sensor_msgs/JointState, the body encoding of ``messages``
  ``body/pose_prefit``          geometry_msgs/PoseStamped, the root joint in the camera frame
(the joint optimisation publishes the final ``body/joint_states`` and ``body/pose``)
The fit (``prefit.windowed.PrefitStream``) runs on the node's stage worker behind a bounded
queue, so the subscriptions never block; when frames come faster than it fits, the queue
drops by ``drop_policy`` and counts it.
"""
from __future__ import annotations

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image, JointState

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.nodes.ingest_node import FRAME_TOPICS as _TOPICS
from vistracker_ros.nodes.messages import FRAME_DECODERS, MessageError, body_root_to_msg, body_to_msg, stamp_ns
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.runtime import ApproximateSync, Group

__all__ = ["PrefitNode"]


class PrefitNode(StageNode):
    def __init__(self, model=None, **kwargs) -> None:
        super().__init__("prefit", **kwargs)
        from vistracker_ros.body import create_body_model
        from vistracker_ros.prefit import PosePrior, PrefitConfig
        from vistracker_ros.prefit.lifter import load_lifter
        from vistracker_ros.prefit.windowed import ITERATIONS, STRIDE, WINDOW, PrefitStream
        from vistracker_ros.smoothnet import SMOOTHNET_BODY_PATH, load_smoothnet

        window, stride, iterations, max_update_seconds = self.window_parameters(WINDOW, STRIDE, ITERATIONS, 0.45)
        flush_after = self.param("flush_after", 1.0, "seconds without input after which pending frames go out")
        policy = self.param("drop_policy", "drop_oldest", "when the queue is full: drop_oldest or drop_newest")
        max_queue = self.param("max_queue", 256, "frames waiting for the fit before drops start")
        # The floor plane is fitted in the camera frame over the stream: a moving camera's floor moves.
        floor = self.param("floor", True, "pull the feet to the floor plane seen so far (false for a moving camera)")
        body_model, body_path = self.body_model_choice()
        model = model or create_body_model(body_model, "fitting_body", body_path)
        self.lifter_path = self.param("lifter", "", "the lifter's weights (empty: the packaged one for upstream "
                                      "OpenPose keypoints; video: and camera: sources set the one trained on MediaPipe's)")
        prior, lifter = PosePrior.load(), load_lifter(self.lifter_path or None)
        silhouette = self.param("silhouette", 0.0, "weight of the person-mask term (the body fills its silhouette; "
                                "0: off; docs/prefit.md)")
        level = self.param("level_camera", True, "the floor's plane for a camera without roll (false: any tilt)")
        height = self.param("camera_height", 0.0, "the camera's height above the floor, m (a robot's TF; "
                            "0: unknown): fixes the body's monocular scale from the floor's plane")
        pitch = self.param("camera_pitch", float("nan"), "the optical axis' angle below the horizon, degrees "
                           "(a robot's TF; NaN: fitted from the feet): the floor's normal")
        smooth = self.param("smooth", True, "SmoothNet over each frame as it leaves the window (its windows "
                            "within the fitted frames; no added latency)")
        smoother = load_smoothnet(SMOOTHNET_BODY_PATH) if smooth else None
        self.cfg = PrefitConfig.from_parameters(floor, level, height, pitch, w_silhouette=silhouette)
        inputs = ["keypoints", "camera_info"] + (["person_mask", "object_mask"] if silhouette > 0 else [])
        log = self.get_logger()

        def make_stage() -> PrefitStream:
            return PrefitStream(model, prior, self.cfg, lifter, window, stride, iterations,
                                max_update_seconds or None, on_restart=log.warning, smoother=smoother)

        self.sync = ApproximateSync(inputs, 0, 10,
                                    on_drop=lambda name, stamp, reason: self.reject(_TOPICS[name], stamp, reason))
        self.run_stage(make_stage, self._publish, flush_after=flush_after, max_queue=max_queue, policy=policy)
        for name in inputs:
            kind = {"keypoints": JointState, "camera_info": CameraInfo}.get(name, Image)
            self.subscribe(kind, _TOPICS[name], lambda m, name=name: self._on(name, m), frames=name == "keypoints")
        self.pub_joints = self.advertise(JointState, "body/joint_states_prefit")
        self.pub_root = self.advertise(PoseStamped, "body/pose_prefit")
        self.required_inputs = [_TOPICS[n] for n in inputs]
        self.required_outputs = ["body/joint_states_prefit"]

    def _on(self, name: str, msg) -> None:
        stamp = stamp_ns(msg.header)
        try:
            item = FRAME_DECODERS[name](msg)
        except MessageError as exc:
            self.reject(_TOPICS[name], stamp, exc)
            return
        for group in self.sync.add(name, stamp, (item, msg.header.frame_id)):
            self._enqueue(group)

    def _enqueue(self, group: Group) -> None:
        ((kp, layout), frame_id), (k, _) = group.items["keypoints"], group.items["camera_info"]
        if layout != self.cfg.layout:
            self.reject("frame/keypoints", group.stamp_ns, "keypoint layout not the fit's",
                        f"keypoints in layout {layout}; this fit expects {self.cfg.layout}")
            return
        if "person_mask" not in group.items:
            self.runner.submit(group.stamp_ns, frame_id, (kp, k))
            return
        (person, _), (obj, _) = group.items["person_mask"], group.items["object_mask"]
        if person.shape != obj.shape or person.shape != (k.height, k.width):
            self.reject("frame/person_mask", group.stamp_ns, "mask size differs from the camera's",
                        f"masks {person.shape[::-1]} / {obj.shape[::-1]}, camera_info {k.width}×{k.height}")
            return
        self.runner.submit(group.stamp_ns, frame_id, (kp, k, person, obj))

    def _publish(self, stamp: int, frame_id: str, params) -> None:
        body = {k: v[0] for k, v in params.numpy().items()}
        self.pub_joints.publish(body_to_msg(body, MAIN_JOINTS, stamp, frame_id))
        self.pub_root.publish(body_root_to_msg(body, stamp, frame_id))
