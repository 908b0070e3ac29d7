"""The detector node: the person's keypoints and mask and the object's mask for a camera that
publishes only images (``detection``: MediaPipe Pose and the object mask tracker).

Subscribes (relative names; the outputs default to siblings of the image topic):
  ``image``          sensor_msgs/Image (rgb8, bgr8, mono8)
  ``object_roi``     sensor_msgs/RegionOfInterest: (re)starts the object's tracking from this box
  ``object/pose``    geometry_msgs/PoseStamped, the graph's tracked object, with ``frame/camera_info``:
                     a lost object's mask is re-seeded from the template (``object``) at the latest pose
Publishes, each with the image's header, what the ingest node takes from upstream otherwise:
  ``person_mask``    sensor_msgs/Image mono8 (empty where no person was found)
  ``keypoints``      sensor_msgs/JointState, BODY_25 (confidence 0 where no person was found)
  ``object_mask``    sensor_msgs/Image mono8 (empty until a box came, or while the object is lost);
                     not published with ``object_masks: upstream`` (another node publishes them)
A frame without a person, an object lost, a box outside the image are counted on /diagnostics
and logged; the frame still goes on, so the ingest node counts it as not tracked.
Run it alone with ``vistracker node detector``.
"""
from __future__ import annotations

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image, JointState, RegionOfInterest

from vistracker_ros.detection import DetectionInput, DetectionStream, ObjectMaskTracker, PersonDetector
from vistracker_ros.detection.facing import FacingCheck, load_facing
from vistracker_ros.detection.person import TRACKING_CONFIDENCE
from vistracker_ros.detection.segmenter import load_segmenter
from vistracker_ros.nodes.messages import (MessageError, camera_info_from_msg, image_from_msg, keypoints_to_msg,
                                           mask_to_msg, object_pose_from_msg, stamp_ns)
from vistracker_ros.nodes.stage import ParameterError, StageNode

__all__ = ["DetectorNode"]


class DetectorNode(StageNode):
    CAMERA_INPUT = True

    def __init__(self, **kwargs) -> None:
        super().__init__("detector", **kwargs)
        self.topics = self.camera_topics(("person_mask", "keypoints", "object_mask", "object_roi"))
        masks = self.param("object_masks", "track", "track: the object's masks from a box; upstream: "
                                                    "another node publishes them")
        if masks not in ("track", "upstream"):
            raise ParameterError(f"node detector: parameter object_masks = {masks!r}: use track or upstream")
        box = self.param("object_box", [0], "x y w h (px) of the object in the first frame (empty or [0]: "
                                            "none, wait for object_roi)")
        if len(box) not in (0, 1, 4):
            raise ParameterError(f"node detector: parameter object_box = {box!r}: give x, y, w, h in pixels")
        self._box = tuple(box) if len(box) == 4 else None
        threshold = self.param("mask_threshold", 0.5, "segmentation probability above which a pixel is the person's")
        confidence = self.param("min_detection_confidence", 0.5, "MediaPipe's person detection threshold")
        tracking = self.param("min_tracking_confidence", TRACKING_CONFIDENCE,
                              "below it MediaPipe looks for the person anew instead of tracking")
        seed = self.param("seed", 0, "the mask tracker's random seed (GrabCut's k-means)")
        learned = self.param("object_segmenter", "learned", "the object's masks by the learned segmenter "
                                                            "('learned') or by GrabCut ('grabcut')")
        if learned not in ("learned", "grabcut"):
            raise ParameterError(f"node detector: parameter object_segmenter = {learned!r}: use learned or grabcut")
        facing = self.param("facing_check", True, "swap MediaPipe's sides for a person the facing check sees "
                                                  "turned away (its mirrored back views)")
        spec = self.param("object", "", "object category or mesh file, to re-seed a lost object's mask from the "
                                        "tracked pose (empty: never)")
        self.track_object = masks == "track"
        template = None
        if spec and self.track_object:
            from vistracker_ros.objects import load_template

            try:
                template = load_template(spec)
            except ValueError as exc:
                raise ParameterError(f"node detector: parameter object = {spec!r}: {exc}") from exc

        def make_stage() -> DetectionStream:
            return DetectionStream(PersonDetector(video=True, min_detection_confidence=confidence,
                                                  min_tracking_confidence=tracking, mask_threshold=threshold),
                                   ObjectMaskTracker(seed=seed, segmenter=load_segmenter() if learned == "learned"
                                                     else None) if self.track_object else None, template,
                                   facing=FacingCheck(load_facing()) if facing else None)

        max_queue = self.param("max_queue", 4, "frames waiting for the detector (a live camera's oldest go first)")
        # The stream holds one frame (its MediaPipe overlaps the frame before): out after a pause.
        self.run_stage(make_stage, self._publish, flush_after=0.1, max_queue=max_queue)
        self.subscribe(Image, self.topics["image"], self._on_image, frames=True)
        self.subscribe(RegionOfInterest, self.topics["object_roi"], self._on_roi)
        self._pose = self._intrinsics = None
        if template is not None:
            self.subscribe(PoseStamped, "object/pose", self._on_pose)
            self.subscribe(CameraInfo, "frame/camera_info", self._on_info)
        self.pubs = {"person_mask": self.advertise(Image, self.topics["person_mask"]),
                     "keypoints": self.advertise(JointState, self.topics["keypoints"])}
        if self.track_object:
            self.pubs["object_mask"] = self.advertise(Image, self.topics["object_mask"])
        self.required_inputs = [self.topics["image"]]
        self.required_outputs = [self.topics["keypoints"]]

    def _on_roi(self, msg: RegionOfInterest) -> None:
        self._box = (msg.x_offset, msg.y_offset, msg.width, msg.height)
        self.get_logger().info(f"object box {self._box} from {self.resolve_topic_name(self.topics['object_roi'])}")

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            self._pose = object_pose_from_msg(msg)
        except MessageError as exc:
            self.reject("object/pose", stamp_ns(msg.header), exc)

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            self._intrinsics = camera_info_from_msg(msg)
        except MessageError as exc:
            self.reject("frame/camera_info", stamp_ns(msg.header), exc)

    def _on_image(self, msg: Image) -> None:
        try:
            image = image_from_msg(msg)
        except MessageError as exc:
            self.reject(self.topics["image"], stamp_ns(msg.header), exc)
            return
        box, self._box = self._box, None
        self.runner.submit(stamp_ns(msg.header), msg.header.frame_id,
                           DetectionInput(image, box, self._pose, self._intrinsics))

    def _publish(self, stamp: int, frame_id: str, detection) -> None:
        for note in detection.notes:
            self.note(note, stamp, self.topics["image"])
        self.pubs["person_mask"].publish(mask_to_msg(detection.person_mask, stamp, frame_id))
        self.pubs["keypoints"].publish(keypoints_to_msg(detection.keypoints, "body25", stamp, frame_id))
        if self.track_object:
            self.pubs["object_mask"].publish(mask_to_msg(detection.object_mask, stamp, frame_id))
