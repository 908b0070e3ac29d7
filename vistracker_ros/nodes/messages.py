"""Our encodings in standard ROS messages, both ways. No custom messages: only std, sensor,
geometry, visualization and diagnostic messages exist as wheels here.

Body (``sensor_msgs/JointState``): one entry per scalar, ``name`` says which, ``position``
holds the value —
  ``<joint>/rx``, ``/ry``, ``/rz``  axis-angle components (rad) of ``global_orient`` (joint
                                    ``root``) and of each body joint, in the model's order;
  ``transl/x``, ``/y``, ``/z``      camera-frame root position (m);
  ``shape/<i>``                     the shape parameters.
Object pose: ``geometry_msgs/PoseStamped``, template → camera frame.
Object visibility: ``sensor_msgs/JointState`` with the single name ``visibility`` in [0, 1].
Every message keeps the stamp and ``frame_id`` of the image it came from.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

__all__ = ["MessageError", "stamp_ns", "header", "body_to_msg", "body_from_msg", "object_pose_to_msg",
           "object_pose_from_msg", "visibility_to_msg", "visibility_from_msg"]


class MessageError(ValueError):
    """A message that does not follow our encoding; the text says what is wrong."""


def stamp_ns(msg_header: Header) -> int:
    return int(msg_header.stamp.sec) * 1_000_000_000 + int(msg_header.stamp.nanosec)


def header(stamp: int, frame_id: str) -> Header:
    return Header(stamp=Time(sec=int(stamp // 1_000_000_000), nanosec=int(stamp % 1_000_000_000)), frame_id=frame_id)


def _body_names(joint_names: tuple[str, ...], shape_dim: int) -> list[str]:
    names = [f"{j}/{a}" for j in ("root", *joint_names) for a in ("rx", "ry", "rz")]
    return names + ["transl/x", "transl/y", "transl/z"] + [f"shape/{i}" for i in range(shape_dim)]


def body_to_msg(body: dict[str, np.ndarray], joint_names: tuple[str, ...], stamp: int, frame_id: str) -> JointState:
    """One frame's body arrays (global_orient (3,), body_pose (J, 3), transl (3,), shape (S,))."""
    shape = np.asarray(body["shape"], float).ravel()
    values = np.concatenate([np.asarray(body["global_orient"], float).ravel(),
                             np.asarray(body["body_pose"], float).ravel(),
                             np.asarray(body["transl"], float).ravel(), shape])
    return JointState(header=header(stamp, frame_id), name=_body_names(joint_names, len(shape)),
                      position=values.tolist())


def body_from_msg(msg: JointState, joint_names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The inverse of ``body_to_msg``; raises MessageError on wrong names, lengths or values."""
    n_rot = 3 * (1 + len(joint_names))
    shape_dim = len(msg.name) - n_rot - 3
    if shape_dim < 0 or list(msg.name) != _body_names(joint_names, shape_dim):
        raise MessageError(f"body JointState names do not follow the encoding for joints {joint_names[:3]}...: "
                           f"got {len(msg.name)} names starting {list(msg.name[:3])}")
    if len(msg.position) != len(msg.name):
        raise MessageError(f"body JointState has {len(msg.name)} names but {len(msg.position)} positions")
    v = np.asarray(msg.position, float)
    if not np.all(np.isfinite(v)):
        raise MessageError("body JointState holds NaN or infinite values")
    return {"global_orient": v[:3], "body_pose": v[3:n_rot].reshape(-1, 3), "transl": v[n_rot:n_rot + 3],
            "shape": v[n_rot + 3:]}


def object_pose_to_msg(rotation: np.ndarray, translation: np.ndarray, stamp: int, frame_id: str) -> PoseStamped:
    msg = PoseStamped(header=header(stamp, frame_id))
    x, y, z, w = Rotation.from_matrix(np.asarray(rotation, float)).as_quat()
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = x, y, z, w
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in translation)
    return msg


def object_pose_from_msg(msg: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
    """(rotation (3, 3), translation (3,)); raises MessageError on a degenerate quaternion."""
    o, p = msg.pose.orientation, msg.pose.position
    q = np.array([o.x, o.y, o.z, o.w], float)
    t = np.array([p.x, p.y, p.z], float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise MessageError("object pose holds NaN or infinite values")
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise MessageError(f"object pose quaternion has norm {np.linalg.norm(q):.4f}, not 1")
    return Rotation.from_quat(q).as_matrix(), t


def visibility_to_msg(visibility: float, stamp: int, frame_id: str) -> JointState:
    return JointState(header=header(stamp, frame_id), name=["visibility"], position=[float(visibility)])


def visibility_from_msg(msg: JointState) -> float:
    if list(msg.name) != ["visibility"] or len(msg.position) != 1:
        raise MessageError(f"visibility JointState must hold the one name 'visibility', got {list(msg.name)}")
    v = float(msg.position[0])
    if not 0.0 <= v <= 1.0:
        raise MessageError(f"visibility {v} lies outside [0, 1]")
    return v
