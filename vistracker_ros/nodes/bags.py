"""rosbag2 files through the pure-Python ``rosbags`` library (rosbag2_py has no wheel here).

Messages cross as CDR bytes: rclpy serialises and publishes them, rosbags stores them, so
no message is converted between two type systems. A bag is a rosbag2 folder; its storage
is MCAP when the name ends in ``.mcap`` (what Foxglove opens), sqlite3 otherwise.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Iterator

from rclpy.serialization import serialize_message

from vistracker_ros.errors import VistrackerError

__all__ = ["BagError", "BagWriter", "message_class", "read_bag"]


class BagError(VistrackerError, ValueError):
    """A bag that cannot be read or written; the text names the file."""


def message_class(msgtype: str):
    """'sensor_msgs/msg/Image' → the rclpy message class."""
    package, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {msgtype} is not installed") from exc


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagWriter:
    """``write(topic, msg or CDR bytes, stamp_ns, msgtype)``; close() (or a with-block) finishes the file."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: already exists (a bag is written once)")
        plugin = StoragePlugin.MCAP if self.path.suffix == ".mcap" else StoragePlugin.SQLITE3
        self._typestore = _typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._writer.open()
        self._connections: dict[str, object] = {}

    def write(self, topic: str, msg, stamp_ns: int, msgtype: str | None = None) -> None:
        if msgtype is None:
            module, name = type(msg).__module__.split(".")[0], type(msg).__name__
            msgtype = f"{module}/msg/{name}"
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
        data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else serialize_message(msg)
        self._writer.write(conn, int(stamp_ns), bytes(data))

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_bag(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, log time ns, CDR bytes) in log-time order."""
    from rosbags.rosbag2 import Reader, ReaderError

    path = Path(path)
    try:
        with Reader(path) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, timestamp, data in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, timestamp, bytes(data)
    except (ReaderError, OSError) as exc:
        raise BagError(f"{path}: cannot read the bag ({exc})") from exc
