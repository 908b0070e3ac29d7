"""The ingest node: synchronises the camera image with its masks and 2D keypoints, checks
them, and hands complete frames on, every part stamped with the image's header.

Subscribes (relative names; the masks, keypoints and camera_info default to siblings of
the image topic, e.g. ``camera/person_mask`` next to ``camera/image_raw``):
  ``image``          sensor_msgs/Image (rgb8, bgr8, mono8)
  ``camera_info``    sensor_msgs/CameraInfo (missing: the ``intrinsics`` or ``fov_deg`` parameter,
                     with a warning)
  ``person_mask``    sensor_msgs/Image mono8
  ``object_mask``    sensor_msgs/Image mono8 (may be empty: the object is occluded)
  ``keypoints``      sensor_msgs/JointState, the keypoint encoding of ``messages``
Publishes ``frame/image``, ``frame/camera_info``, ``frame/person_mask``,
``frame/object_mask`` and ``frame/keypoints``, all with the image's stamp and frame_id.
"""
from __future__ import annotations

from collections import deque

from sensor_msgs.msg import CameraInfo, Image, JointState

from vistracker_ros.geometry import KINECT_K1, CameraIntrinsics
from vistracker_ros.nodes.messages import (MessageError, camera_info_from_msg, camera_info_to_msg, image_from_msg,
                                           keypoints_from_msg, mask_from_msg, stamp_ns)
from vistracker_ros.nodes.stage import StageNode
from vistracker_ros.runtime import ApproximateSync, Frame, FrameError, Group, validate_frame

__all__ = ["IngestNode"]

FRAME_TOPICS = {"image": "frame/image", "camera_info": "frame/camera_info", "person_mask": "frame/person_mask",
                "object_mask": "frame/object_mask", "keypoints": "frame/keypoints"}


class IngestNode(StageNode):
    CAMERA_INPUT = True

    def __init__(self, **kwargs) -> None:
        super().__init__("ingest", **kwargs)
        self.topics = self.camera_topics(("camera_info", "person_mask", "object_mask", "keypoints"))
        slop = self.param("slop", 0.01, "seconds by which an image's masks and keypoints may be off its stamp")
        queue = self.param("sync_queue", 10, "messages per input waiting for their partners")
        fallback = self.param("intrinsics", [0.0], "fx fy cx cy (px) when no camera_info arrives "
                                                    "(empty or [0]: the Kinect k1 scaled to the image)")
        self.fallback = list(fallback) if len(fallback) == 4 else None
        self.fov_deg = self.param("fov_deg", 0.0, "horizontal field of view (degrees) when no camera_info arrives and "
                                                  "no intrinsics are given (0: the Kinect k1's, 96°, scaled)")
        self.min_person_pixels = self.param("min_person_pixels", 16, "a person mask with fewer pixels is empty")
        self.intrinsics: CameraIntrinsics | None = None
        self._info_stamps: dict[int, CameraIntrinsics] = {}
        # Complete frames whose camera_info (same stamp) has not come yet wait for it, in order, at
        # most camera_info_wait seconds; then the latest camera_info (or the fallback) serves.
        # Once a frame has waited in vain with no camera_info ever heard, the camera has none:
        # later frames go at once, until one arrives. (Asking the ROS graph for a camera_info
        # publisher instead races discovery: data can flow before the graph lists its publisher.)
        self.info_wait = self.param("camera_info_wait", 1.0, "seconds a frame waits for its camera_info")
        self._waiting: deque[tuple[Group, float]] = deque()
        self._no_camera_info = False
        self._warned_fallback = False
        self.create_timer(0.05, self._release_waiting)
        self.sync = ApproximateSync(["image", "person_mask", "object_mask", "keypoints"], int(slop * 1e9), queue,
                                    on_drop=lambda name, stamp, reason: self.reject(self.topics[name], stamp, reason))
        for name, decode in (("image", image_from_msg), ("person_mask", lambda m: mask_from_msg(m, "person mask")),
                             ("object_mask", lambda m: mask_from_msg(m, "object mask")),
                             ("keypoints", keypoints_from_msg)):
            kind = JointState if name == "keypoints" else Image
            self.subscribe(kind, self.topics[name], lambda m, n=name, d=decode: self._on(n, d, m),
                           frames=name == "image")
        self.subscribe(CameraInfo, self.topics["camera_info"], self._on_info)
        self.pubs = {name: self.advertise(CameraInfo if name == "camera_info" else
                                          JointState if name == "keypoints" else Image, topic)
                     for name, topic in FRAME_TOPICS.items()}
        self.required_inputs = [self.topics[n] for n in ("image", "person_mask", "object_mask", "keypoints")]
        self.required_outputs = [FRAME_TOPICS["keypoints"], FRAME_TOPICS["camera_info"]]

    def queue_depth(self) -> int:
        return self.sync.pending() + len(self._waiting)

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            self.intrinsics = camera_info_from_msg(msg)
        except MessageError as exc:
            self.get_logger().warning(f"ignored a camera_info on {self.resolve_topic_name(self.topics['camera_info'])}:"
                                      f" {exc}")
            return
        stamp = stamp_ns(msg.header)
        self._info_stamps[stamp] = self.intrinsics
        self._no_camera_info = False
        while len(self._info_stamps) > 64:
            self._info_stamps.pop(next(iter(self._info_stamps)))
        self._release_waiting()

    def _complete(self, group: Group) -> None:
        self._waiting.append((group, self.now_s()))
        self._release_waiting()

    def finish(self) -> None:
        """No more frames; those waiting for their camera_info go with the latest one (or the fallback)."""
        super().finish()
        self._release_waiting(final=True)

    def _release_waiting(self, final: bool = False) -> None:
        while self._waiting:
            group, since = self._waiting[0]
            if self._info_for(group.stamp_ns) is None and not final:
                if not self._no_camera_info and self.now_s() - since < self.info_wait and len(self._waiting) < 30:
                    break
                self._no_camera_info = not self._info_stamps
            self._waiting.popleft()
            self._process(group)

    def _on(self, name: str, decode, msg) -> None:
        stamp = stamp_ns(msg.header)
        try:
            item = decode(msg)
        except MessageError as exc:
            self.reject(self.topics[name], stamp, exc)
            return
        for group in self.sync.add(name, stamp, (item, msg)):
            self._complete(group)

    def _info_for(self, stamp: int) -> CameraIntrinsics | None:
        """The camera_info stamped within the slop of ``stamp``, if one came."""
        if stamp in self._info_stamps:
            return self._info_stamps[stamp]
        near = [t for t in self._info_stamps if abs(t - stamp) <= self.sync.slop_ns]
        return self._info_stamps[min(near, key=lambda t: abs(t - stamp))] if near else None

    def _camera(self, stamp: int, width: int, height: int) -> CameraIntrinsics:
        info = self._info_for(stamp)
        if info is not None:
            return info
        if self.intrinsics is not None:
            return self.intrinsics
        if not self._warned_fallback:
            source = ("the intrinsics parameter" if self.fallback else
                      f"a {self.fov_deg:g}° horizontal field of view (fov_deg)" if self.fov_deg > 0 else
                      "the Kinect k1 intrinsics scaled to the image")
            self.get_logger().warning(f"no camera_info on {self.resolve_topic_name(self.topics['camera_info'])}: "
                                      f"using {source}")
            self._warned_fallback = True
        if self.fallback:
            fx, fy, cx, cy = (float(v) for v in self.fallback)
            return CameraIntrinsics(fx, fy, cx, cy, width, height)
        if self.fov_deg > 0:
            return CameraIntrinsics.from_fov(self.fov_deg, width, height)
        return KINECT_K1.scaled(width, height)

    def _process(self, group: Group) -> None:
        t0 = self.now_s()
        (image, image_msg), (person, person_msg) = group.items["image"], group.items["person_mask"]
        (obj, obj_msg), ((kp, layout), kp_msg) = group.items["object_mask"], group.items["keypoints"]
        h, w = image.shape[:2]
        frame = Frame(group.stamp_ns, image_msg.header.frame_id, image, person, obj, kp, layout, self._camera(group.stamp_ns, w, h))
        try:
            validate_frame(frame, self.min_person_pixels)
        except FrameError as exc:
            self.reject(self.topics["image"], group.stamp_ns, exc)
            return
        head = image_msg.header
        info = camera_info_to_msg(frame.intrinsics, group.stamp_ns, head.frame_id)
        for msg in (person_msg, obj_msg, kp_msg):
            msg.header = head
        for name, msg in (("image", image_msg), ("camera_info", info), ("person_mask", person_msg),
                          ("object_mask", obj_msg), ("keypoints", kp_msg)):
            self.pubs[name].publish(msg)
        self.stats.processed += 1
        self.stats.latencies.append(self.now_s() - t0)
