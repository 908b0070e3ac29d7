"""Where frames come from: a BEHAVE-layout folder, a bag or a video file, as publishers of the camera topics.

A source yields frames: (stamp_ns, [(topic, message class, message or CDR bytes), ...]),
the image first. Topics are relative (``camera/image_raw``, ``camera/camera_info``,
``camera/person_mask``, ``camera/object_mask``, ``camera/keypoints``), so the graph's
namespace applies; a bag's absolute names lose their leading slash for the same reason.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from vistracker_ros.errors import VistrackerError
from vistracker_ros.nodes.bags import BagWriter, message_class, read_bag
from vistracker_ros.nodes.messages import (camera_info_to_msg, header, image_to_msg, keypoints_to_msg,
                                           mask_to_msg)

__all__ = ["CAMERA_TOPICS", "SourceError", "SourceNode", "bag_frames", "sequence_frames", "sequence_to_bag",
           "video_frames"]

CAMERA_TOPICS = ("camera/image_raw", "camera/camera_info", "camera/person_mask", "camera/object_mask",
                 "camera/keypoints")

SourceFrame = tuple[int, list[tuple[str, type, object]]]


class SourceError(VistrackerError, ValueError):
    """A source that cannot be read: a video OpenCV cannot open, one without a frame rate."""


def sequence_frames(seq, frame_id: str = "camera", frames: int | None = None) -> Iterator[SourceFrame]:
    """The frames of a BehaveSequence as messages, each stamped with its frame time."""
    from sensor_msgs.msg import CameraInfo, Image, JointState

    for i in range(len(seq) if frames is None else min(frames, len(seq))):
        f = seq.frame(i)
        yield f.stamp_ns, [
            ("camera/image_raw", Image, image_to_msg(f.image, f.stamp_ns, frame_id)),
            ("camera/camera_info", CameraInfo, camera_info_to_msg(seq.intrinsics, f.stamp_ns, frame_id)),
            ("camera/person_mask", Image, mask_to_msg(f.person_mask, f.stamp_ns, frame_id)),
            ("camera/object_mask", Image, mask_to_msg(f.object_mask, f.stamp_ns, frame_id)),
            ("camera/keypoints", JointState, keypoints_to_msg(f.keypoints, "body25", f.stamp_ns, frame_id)),
        ]


def video_frames(path: str | Path, frame_id: str = "camera", log=print, max_bad: int = 10) -> Iterator[SourceFrame]:
    """A video file's frames as images alone (the detector makes the rest), stamped from the
    file's frame rate: frame i at i / fps seconds. A frame that cannot be decoded is logged with
    its index and skipped; ``max_bad`` in a row end the stream."""
    import cv2
    from sensor_msgs.msg import Image

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise SourceError(f"{path}: OpenCV cannot open this video")
    try:
        rate = cap.get(cv2.CAP_PROP_FPS)
        if not rate > 0:  # also NaN
            raise SourceError(f"{path}: OpenCV reads no frame rate from this video, so its frames have no stamps")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))  # ≤ 0 where the container does not say
        index, bad = 0, 0
        while count <= 0 or index < count:
            ok, bgr = cap.read()
            if ok:
                bad = 0
                stamp = int(round(index / rate * 1e9))
                yield stamp, [("camera/image_raw", Image, image_to_msg(bgr[..., ::-1], stamp, frame_id))]
            elif count <= 0 or index == count - 1:
                break  # the end of the file
            else:
                bad += 1
                log(f"error: {path}: frame {index} could not be decoded; skipped")
                if bad >= max_bad:
                    log(f"error: {path}: {bad} frames in a row could not be decoded; the stream ends at frame {index}")
                    break
            index += 1
    finally:
        cap.release()


def bag_frames(path: str | Path, image_topic: str = "/camera/image_raw") -> Iterator[SourceFrame]:
    """A bag's messages grouped into frames: each image with what follows it up to the next image."""
    current: SourceFrame | None = None
    for topic, msgtype, stamp, data in read_bag(path):
        relative = topic.lstrip("/")
        if topic == image_topic:
            if current is not None:
                yield current
            current = (stamp, [])
        if current is None:  # messages before the first image belong to it
            current = (stamp, [])
        current[1].append((relative, message_class(msgtype), data))
    if current is not None:
        yield current


def sequence_to_bag(seq, path: str | Path, frames: int | None = None) -> int:
    """Writes a sequence's camera topics (absolute names) to a bag; returns the frame count."""
    n = 0
    with BagWriter(path) as bag:
        for stamp, messages in sequence_frames(seq, frames=frames):
            for topic, _, msg in messages:
                bag.write("/" + topic, msg, stamp)
            n += 1
    return n


class SourceNode(Node):
    """Publishes frames on their topics; with ``clock`` also /clock at each frame's stamp (sim time)."""

    def __init__(self, clock: bool = False, **kwargs) -> None:
        super().__init__("source", **kwargs)
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from sensor_msgs.msg import CameraInfo, Image, JointState

        self._qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        kinds = (Image, CameraInfo, Image, Image, JointState)
        self._pubs = {t: self.create_publisher(c, t, self._qos) for t, c in zip(CAMERA_TOPICS, kinds)}
        self._clock = self.create_publisher(Clock, "/clock", 10) if clock else None

    def publish_frame(self, frame: SourceFrame) -> None:
        stamp, messages = frame
        if self._clock is not None:
            self._clock.publish(Clock(clock=header(stamp, "").stamp))
        for topic, cls, msg in messages:
            pub = self._pubs.get(topic)
            if pub is None:
                pub = self._pubs[topic] = self.create_publisher(cls, topic, self._qos)
            pub.publish(msg)

    def topics(self) -> list[str]:
        """The camera topics it publishes on, in its namespace (/clock, global, is not one)."""
        return list(self._pubs)

    def subscribed(self) -> bool:
        """Whether every camera topic has a subscriber yet (discovery takes a moment)."""
        return all(self._pubs[t].get_subscription_count() > 0 for t in CAMERA_TOPICS)
