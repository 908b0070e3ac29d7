"""What `vistracker run` keeps of the outputs: the results format (--out) and an MCAP bag (--record)."""
from __future__ import annotations

import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image, JointState, PointCloud2

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.nodes.bags import BagWriter
from vistracker_ros.nodes.messages import (body_from_msg, contacts_from_msg, object_pose_from_msg, stamp_ns,
                                           visibility_from_msg)
from vistracker_ros.nodes.stage import RELIABLE
from vistracker_ros.objects.contacts import part_names

__all__ = ["OUTPUT_TOPICS", "BagRecorder", "ResultsRecorder"]

# (topic, message type) of every output of the graph.
OUTPUT_TOPICS = (("body/joint_states", "sensor_msgs/msg/JointState"), ("body/pose", "geometry_msgs/msg/PoseStamped"),
                 ("object/pose", "geometry_msgs/msg/PoseStamped"), ("object/visibility", "sensor_msgs/msg/JointState"),
                 ("markers", "visualization_msgs/msg/MarkerArray"), ("contacts", "sensor_msgs/msg/PointCloud2"),
                 ("object/pose_raw", "geometry_msgs/msg/PoseStamped"), ("contacts_raw", "sensor_msgs/msg/PointCloud2"),
                 ("body/joint_states_prefit", "sensor_msgs/msg/JointState"),
                 ("body/pose_prefit", "geometry_msgs/msg/PoseStamped"),
                 ("object/pose_hvop", "geometry_msgs/msg/PoseStamped"), ("sifnet/points", "sensor_msgs/msg/PointCloud2"),
                 ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"))


class ResultsRecorder(Node):
    """Collects body and object outputs by stamp; ``results()`` gives them in the results format.
    A frame's output is its body on ``TOPIC``.

    ``keep=False`` (no --out on an endless stream) keeps only the latest ``window`` outputs,
    for the latency figures, so memory stays bounded; ``count`` counts them all.
    """

    TOPIC = "body/joint_states"
    OBJECT_TOPIC = "object/pose"

    def __init__(self, keep: bool = True, window: int = 2000, image_topic: str | None = None, **kwargs) -> None:
        super().__init__("results_recorder", **kwargs)
        self.keep, self.window, self.count = keep, window, 0
        self.bodies: dict[int, dict] = {}
        self.objects: dict[int, tuple] = {}
        self.visibility: dict[int, float] = {}
        self.contacts: dict[int, dict] = {}
        self.arrival: dict[int, float] = {}
        # A live camera's images: stamp → when heard (perf_counter s), the latest ``window`` of them.
        self.images: dict[int, float] = {}
        self.first_image: float | None = None  # when the first came (the throughput's start)
        self.image_size: tuple[int, int] | None = None
        if image_topic:
            self.create_subscription(Image, image_topic, self._on_image, qos_profile_sensor_data)
        self.create_subscription(JointState, self.TOPIC, self._on_body, RELIABLE)
        self.create_subscription(PoseStamped, self.OBJECT_TOPIC, self._on_object, RELIABLE)
        self.create_subscription(JointState, "object/visibility", self._on_visibility, RELIABLE)
        self.create_subscription(PointCloud2, "contacts", self._on_contacts, RELIABLE)
        # Each stage's last /diagnostics values and when they came (perf_counter s), by its full name.
        self.stage_values: dict[str, dict[str, str]] = {}
        self.stage_heard: dict[str, float] = {}
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.stage_values[status.hardware_id] = {kv.key: kv.value for kv in status.values}
            self.stage_heard[status.hardware_id] = time.perf_counter()

    def _on_image(self, msg: Image) -> None:
        self.images[stamp_ns(msg.header)] = now = time.perf_counter()
        self.first_image = self.first_image or now
        self.image_size = self.image_size or (int(msg.width), int(msg.height))
        while len(self.images) > self.window:
            self.images.pop(next(iter(self.images)))

    def connected(self, node: str) -> bool:
        return self.stage_values.get(node, {}).get("connected") == "true"

    def _on_body(self, msg: JointState) -> None:
        stamp = stamp_ns(msg.header)
        self.bodies[stamp] = body_from_msg(msg, MAIN_JOINTS)
        self.arrival[stamp] = time.perf_counter()
        self.count += 1
        if not self.keep:
            for store in (self.bodies, self.arrival, self.objects, self.visibility, self.contacts):
                while len(store) > self.window:
                    store.pop(next(iter(store)))

    def _on_object(self, msg: PoseStamped) -> None:
        self.objects[stamp_ns(msg.header)] = object_pose_from_msg(msg)

    def _on_visibility(self, msg: JointState) -> None:
        self.visibility[stamp_ns(msg.header)] = visibility_from_msg(msg)

    def _on_contacts(self, msg: PointCloud2) -> None:
        parts = contacts_from_msg(msg)["parts"]
        self.contacts[stamp_ns(msg.header)] = {"parts": part_names(parts), "vertices": int(len(parts))}

    def results(self, names: dict[int, str], body_model: str, category: str | None, fps: float | None):
        """``names``: stamp → frame name of every input frame; frames without output are invalid."""
        from vistracker_ros.results import FrameResult, Results

        out = Results(body_model=body_model, object_category=category, fps=fps)
        for stamp, name in sorted(names.items()):
            body = self.bodies.get(stamp)
            rot, transl = self.objects.get(stamp, (None, None))
            out.frames.append(FrameResult(name=name, stamp_ns=stamp, valid=body is not None, body=body,
                                          object_rotation=rot, object_translation=transl,
                                          object_visibility=self.visibility.get(stamp),
                                          contacts=self.contacts.get(stamp)))
        return out


class BagRecorder(Node):
    """Writes the output topics, as published, to a bag (MCAP for a ``.mcap`` name)."""

    def __init__(self, path: str | Path, **kwargs) -> None:
        super().__init__("bag_recorder", **kwargs)
        from vistracker_ros.nodes.bags import message_class

        self.writer = BagWriter(path)
        self.lock = threading.Lock()
        self.count = 0
        self.per_topic: dict[str, int] = {}
        for topic, msgtype in OUTPUT_TOPICS:
            name = self.resolve_topic_name(topic)
            self.create_subscription(message_class(msgtype), topic,
                                     lambda data, n=name, t=msgtype: self._write(n, t, data), RELIABLE, raw=True)

    def _write(self, topic: str, msgtype: str, data: bytes) -> None:
        with self.lock:
            self.writer.write(topic, data, self.get_clock().now().nanoseconds, msgtype)
            self.count += 1
            self.per_topic[topic] = self.per_topic.get(topic, 0) + 1

    def close(self) -> None:
        with self.lock:
            self.writer.close()
