"""Our encodings in standard ROS messages, both ways. No custom messages: only std, sensor,
geometry, visualization and diagnostic messages exist as wheels here.

Body (``sensor_msgs/JointState``): one entry per scalar, ``name`` says which, ``position``
holds the value —
  ``<joint>/rx``, ``/ry``, ``/rz``  axis-angle components (rad) of ``global_orient`` (joint
                                    ``root``) and of each body joint, in the model's order;
  ``transl/x``, ``/y``, ``/z``      camera-frame root position (m);
  ``shape/<i>``                     the shape parameters.
Body root: ``geometry_msgs/PoseStamped``, the root joint's rotation and position (camera frame).
Object pose: ``geometry_msgs/PoseStamped``, template → camera frame.
Object visibility: ``sensor_msgs/JointState`` with the single name ``visibility`` in [0, 1].
2D keypoints (``sensor_msgs/JointState``; no standard message exists): one entry per
keypoint, ``name`` the keypoint's name in its layout (BODY_25, COCO-17 or MediaPipe-33
spelling of ``body.layouts``, all of a layout in its order), ``position`` its x pixel,
``velocity`` its y pixel, ``effort`` its confidence in [0, 1] (0: not detected).
Contacts (``sensor_msgs/PointCloud2``, one point per touching body vertex; RViz and
Foxglove draw it): fields ``x``, ``y``, ``z`` the body vertex, ``object_x``, ``object_y``,
``object_z`` the object surface point nearest it (float32, m, camera frame), ``distance``
the vertex's signed distance to the surface (float32, m, negative inside) and ``part`` its
body part (uint8, index into ``body.parts.PART_NAMES``). An empty cloud: no contact.
SIF-Net's points (``sensor_msgs/PointCloud2``, what the joint optimisation fits to): fields
``x``, ``y``, ``z`` (float32, m, camera frame), ``distance`` the predicted distance to the other
surface (float32, m), ``part`` the predicted body part (uint8) and ``surface`` (uint8): 0 for a
point SIF-Net found on the object (distance: to the human), 1 for a vertex of the SMPL-T body
it was given (distance: to the object; part: the vertex's own).
Images: ``sensor_msgs/Image`` rgb8, bgr8 or mono8; masks mono8, nonzero inside.
Every message keeps the stamp and ``frame_id`` of the image it came from.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from vistracker_ros.body.layouts import LAYOUTS, layout_names
from vistracker_ros.errors import InputError
from vistracker_ros.geometry import CameraIntrinsics

__all__ = ["MessageError", "stamp_ns", "header", "body_to_msg", "body_from_msg", "body_root_to_msg",
           "object_pose_to_msg", "object_pose_from_msg", "visibility_to_msg", "visibility_from_msg",
           "image_to_msg", "image_from_msg", "mask_to_msg", "mask_from_msg", "camera_info_to_msg",
           "camera_info_from_msg", "keypoints_to_msg", "keypoints_from_msg", "contacts_to_msg",
           "contacts_from_msg", "sif_points_to_msg", "sif_points_from_msg", "markers_to_msg", "FRAME_DECODERS"]


class MessageError(InputError):
    """A message that does not follow our encoding; ``reason`` names the kind of fault, the text what is wrong."""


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
                           f"got {len(msg.name)} names starting {list(msg.name[:3])}", "malformed body")
    if len(msg.position) != len(msg.name):
        raise MessageError(f"body JointState has {len(msg.name)} names but {len(msg.position)} positions", "malformed body")
    v = np.asarray(msg.position, float)
    if not np.all(np.isfinite(v)):
        raise MessageError("body JointState holds NaN or infinite values", "malformed body")
    return {"global_orient": v[:3], "body_pose": v[3:n_rot].reshape(-1, 3), "transl": v[n_rot:n_rot + 3],
            "shape": v[n_rot + 3:]}


def _pose_msg(rotation: np.ndarray, translation: np.ndarray, stamp: int, frame_id: str) -> PoseStamped:
    msg = PoseStamped(header=header(stamp, frame_id))
    x, y, z, w = Rotation.from_matrix(np.asarray(rotation, float)).as_quat()
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = x, y, z, w
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in translation)
    return msg


def body_root_to_msg(body: dict[str, np.ndarray], stamp: int, frame_id: str) -> PoseStamped:
    """The root joint's pose: rotation ``global_orient``, position ``transl`` (the root sits at it)."""
    return _pose_msg(Rotation.from_rotvec(np.asarray(body["global_orient"], float)).as_matrix(), body["transl"],
                     stamp, frame_id)


def object_pose_to_msg(rotation: np.ndarray, translation: np.ndarray, stamp: int, frame_id: str) -> PoseStamped:
    return _pose_msg(rotation, translation, stamp, frame_id)


def object_pose_from_msg(msg: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
    """(rotation (3, 3), translation (3,)); raises MessageError on a degenerate quaternion."""
    o, p = msg.pose.orientation, msg.pose.position
    q = np.array([o.x, o.y, o.z, o.w], float)
    t = np.array([p.x, p.y, p.z], float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise MessageError("object pose holds NaN or infinite values", "malformed object pose")
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise MessageError(f"object pose quaternion has norm {np.linalg.norm(q):.4f}, not 1", "malformed object pose")
    return Rotation.from_quat(q).as_matrix(), t


def visibility_to_msg(visibility: float, stamp: int, frame_id: str) -> JointState:
    return JointState(header=header(stamp, frame_id), name=["visibility"], position=[float(visibility)])


def visibility_from_msg(msg: JointState) -> float:
    if list(msg.name) != ["visibility"] or len(msg.position) != 1:
        raise MessageError(f"visibility JointState must hold the one name 'visibility', got {list(msg.name)}", "malformed visibility")
    v = float(msg.position[0])
    if not 0.0 <= v <= 1.0:
        raise MessageError(f"visibility {v} lies outside [0, 1]", "malformed visibility")
    return v


_CHANNELS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "8UC1": 1, "8UC3": 3}


def _pixels(msg: Image, what: str) -> np.ndarray:
    """(H, W, C) uint8 view of an image message; MessageError on a bad encoding or size."""
    if msg.encoding not in _CHANNELS:
        raise MessageError(f"{what} has encoding {msg.encoding!r}; supported: {', '.join(_CHANNELS)}",
                           f"{what}: unsupported encoding")
    c = _CHANNELS[msg.encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h == 0 or w == 0:
        raise MessageError(f"{what} is empty ({w}x{h})", f"{what}: malformed")
    if step < w * c or len(msg.data) != h * step:
        raise MessageError(f"{what} is {w}x{h} {msg.encoding} with step {step}, but holds {len(msg.data)} bytes "
                           f"(needs {h * max(step, w * c)})", f"{what}: malformed")
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, (bytes, bytearray)) else msg.data, np.uint8)
    return data.reshape(h, step)[:, :w * c].reshape(h, w, c)


def image_to_msg(image: np.ndarray, stamp: int, frame_id: str) -> Image:
    """(H, W, 3) RGB uint8 → rgb8."""
    image = np.ascontiguousarray(image, np.uint8)
    h, w = image.shape[:2]
    return Image(header=header(stamp, frame_id), height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w,
                 data=image.tobytes())


def image_from_msg(msg: Image) -> np.ndarray:
    """(H, W, 3) RGB uint8 from rgb8, bgr8 or mono8."""
    px = _pixels(msg, "image")
    if px.shape[2] == 1:
        return np.repeat(px, 3, axis=2)
    return px[..., ::-1].copy() if msg.encoding == "bgr8" else px.copy()


def mask_to_msg(mask: np.ndarray, stamp: int, frame_id: str) -> Image:
    m = np.ascontiguousarray(np.asarray(mask, bool).astype(np.uint8) * 255)
    return Image(header=header(stamp, frame_id), height=m.shape[0], width=m.shape[1], encoding="mono8",
                 is_bigendian=0, step=m.shape[1], data=m.tobytes())


def mask_from_msg(msg: Image, what: str = "mask") -> np.ndarray:
    """(H, W) bool from mono8 (nonzero inside; BEHAVE's JPEG masks: above 127)."""
    px = _pixels(msg, what)
    if px.shape[2] != 1:
        raise MessageError(f"{what} has encoding {msg.encoding!r}; masks are mono8", f"{what}: unsupported encoding")
    return px[..., 0] > 127


def camera_info_to_msg(k: CameraIntrinsics, stamp: int, frame_id: str) -> CameraInfo:
    msg = CameraInfo(header=header(stamp, frame_id), height=k.height, width=k.width, distortion_model="plumb_bob")
    msg.k = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
    msg.p = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.d = [0.0] * 5
    return msg


def camera_info_from_msg(msg: CameraInfo) -> CameraIntrinsics:
    """Intrinsics from K (the images are taken as rectified: D is not applied)."""
    fx, _, cx, _, fy, cy = (float(v) for v in list(msg.k)[:6])
    if not (fx > 0 and fy > 0 and msg.width > 0 and msg.height > 0 and np.isfinite([fx, fy, cx, cy]).all()):
        raise MessageError(f"camera_info has no usable K (fx {fx}, fy {fy}) or size {msg.width}x{msg.height}", "malformed camera_info")
    return CameraIntrinsics(fx, fy, cx, cy, int(msg.width), int(msg.height))


def keypoints_to_msg(keypoints: np.ndarray, layout: str, stamp: int, frame_id: str) -> JointState:
    """(K, 3) x, y, confidence in the layout's order → the keypoint encoding."""
    kp = np.asarray(keypoints, float)
    return JointState(header=header(stamp, frame_id), name=list(layout_names(layout)), position=kp[:, 0].tolist(),
                      velocity=kp[:, 1].tolist(), effort=kp[:, 2].tolist())


def keypoints_from_msg(msg: JointState) -> tuple[np.ndarray, str]:
    """((K, 3) x, y, confidence; layout name); MessageError on unknown names, lengths or values."""
    names = tuple(msg.name)
    layout = next((lay for lay in LAYOUTS if layout_names(lay) == names), None)
    if layout is None:
        raise MessageError(f"keypoints: {len(names)} names starting {list(names[:3])} match no layout "
                           f"({', '.join(LAYOUTS)}, each complete and in order)", "malformed keypoints")
    if not len(msg.position) == len(msg.velocity) == len(msg.effort) == len(names):
        raise MessageError(f"keypoints: {len(names)} names but {len(msg.position)} x, {len(msg.velocity)} y and "
                           f"{len(msg.effort)} confidences", "malformed keypoints")
    kp = np.stack([np.asarray(msg.position, float), np.asarray(msg.velocity, float), np.asarray(msg.effort, float)], 1)
    if not np.isfinite(kp).all():
        bad = [names[i] for i in np.flatnonzero(~np.isfinite(kp).all(1))]
        raise MessageError(f"keypoints hold NaN or infinite values at {', '.join(bad[:4])}", "malformed keypoints")
    if (kp[:, 2] < 0).any() or (kp[:, 2] > 1).any():
        raise MessageError("keypoint confidences lie outside [0, 1]", "malformed keypoints")
    return kp, layout


def _cloud_dtype(fields: tuple[tuple[str, str], ...]) -> np.dtype:
    """Fields of 4 bytes each (float32 or uint8 padded), in order: one layout per cloud encoding."""
    return np.dtype({"names": [n for n, _ in fields], "formats": [f for _, f in fields],
                     "offsets": [4 * i for i in range(len(fields))], "itemsize": 4 * len(fields)})


def _cloud_to_msg(fields: tuple[tuple[str, str], ...], columns: dict[str, np.ndarray], n: int, stamp: int,
                  frame_id: str) -> PointCloud2:
    dtype = _cloud_dtype(fields)
    cloud = np.zeros(n, dtype)
    for name, values in columns.items():
        cloud[name] = values
    msg_fields = [PointField(name=name, offset=dtype.fields[name][1],
                             datatype=PointField.UINT8 if fmt == "u1" else PointField.FLOAT32, count=1)
                  for name, fmt in fields]
    return PointCloud2(header=header(stamp, frame_id), height=1, width=n, fields=msg_fields, is_bigendian=False,
                       point_step=dtype.itemsize, row_step=dtype.itemsize * n, data=cloud.tobytes(), is_dense=True)


def _cloud_from_msg(msg: PointCloud2, fields: tuple[tuple[str, str], ...], what: str) -> np.ndarray:
    """The structured array of a cloud in the ``fields`` encoding; ``what`` names the encoding in errors."""
    dtype = _cloud_dtype(fields)
    offsets = {f.name: f.offset for f in msg.fields}
    if offsets != {n: dtype.fields[n][1] for n, _ in fields} or msg.point_step != dtype.itemsize:
        raise MessageError(f"{what} PointCloud2 fields {sorted(offsets)} (point_step {msg.point_step}) are not "
                           f"the {what} encoding {[n for n, _ in fields]}", f"malformed {what}")
    n = msg.width * msg.height
    if len(msg.data) != dtype.itemsize * n:
        raise MessageError(f"{what} PointCloud2 holds {len(msg.data)} bytes for {n} points of {dtype.itemsize}",
                           f"malformed {what}")
    cloud = np.frombuffer(bytes(msg.data), dtype, n)
    floats = [name for name, fmt in fields if fmt != "u1"]
    if n and not all(np.isfinite(cloud[name]).all() for name in floats):
        raise MessageError(f"{what} PointCloud2 holds NaN or infinite values", f"malformed {what}")
    return cloud


_CONTACT_FIELDS = (("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("object_x", "<f4"), ("object_y", "<f4"),
                   ("object_z", "<f4"), ("distance", "<f4"), ("part", "u1"))


def contacts_to_msg(contacts, stamp: int, frame_id: str) -> PointCloud2:
    """``objects.contacts.Contacts`` → PointCloud2 (the encoding above)."""
    columns = {"distance": contacts.distances, "part": contacts.parts}
    for i, axis in enumerate("xyz"):
        columns[axis], columns[f"object_{axis}"] = contacts.body_points[:, i], contacts.object_points[:, i]
    return _cloud_to_msg(_CONTACT_FIELDS, columns, len(contacts), stamp, frame_id)


def contacts_from_msg(msg: PointCloud2) -> dict[str, np.ndarray]:
    """PointCloud2 in the contacts encoding → arrays body_points (N, 3), object_points (N, 3),
    distances (N,), parts (N,)."""
    cloud = _cloud_from_msg(msg, _CONTACT_FIELDS, "contacts")
    return {"body_points": np.stack([cloud[a] for a in "xyz"], 1).astype(np.float64),
            "object_points": np.stack([cloud[f"object_{a}"] for a in "xyz"], 1).astype(np.float64),
            "distances": cloud["distance"].astype(np.float64), "parts": cloud["part"].astype(np.int64)}


_SIF_FIELDS = (("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("distance", "<f4"), ("part", "u1"), ("surface", "u1"))
SURFACE_OBJECT, SURFACE_BODY = 0, 1


def sif_points_to_msg(output, body_parts: np.ndarray, stamp: int, frame_id: str) -> PointCloud2:
    """A ``sifnet.SifNetOutput``'s points → PointCloud2 (the SIF-Net points encoding above);
    body_parts (V,): the body model's part of each SMPL-T vertex."""
    obj, body = np.asarray(output.object_points).reshape(-1, 3), np.asarray(output.human_points).reshape(-1, 3)
    xyz = np.concatenate([obj, body])
    columns = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
               "distance": np.concatenate([output.object_udf_h, output.human_udf_o]),
               "part": np.concatenate([output.object_parts, body_parts]),
               "surface": np.repeat([SURFACE_OBJECT, SURFACE_BODY], [len(obj), len(body)])}
    return _cloud_to_msg(_SIF_FIELDS, columns, len(xyz), stamp, frame_id)


def sif_points_from_msg(msg: PointCloud2) -> dict[str, np.ndarray]:
    """PointCloud2 in the SIF-Net points encoding → float32 / int64 arrays object_points (N, 3),
    object_udf_h (N,), object_parts (N,), body_vertices (V, 3), body_udf_o (V,), body_parts (V,)."""
    cloud = _cloud_from_msg(msg, _SIF_FIELDS, "SIF-Net points")
    if not np.isin(cloud["surface"], (SURFACE_OBJECT, SURFACE_BODY)).all():
        raise MessageError("SIF-Net points PointCloud2 has a surface other than 0 (object) or 1 (body)",
                           "malformed SIF-Net points")
    xyz = np.stack([cloud[a] for a in "xyz"], 1).astype(np.float32)
    out = {}
    for prefix, surface, dist in (("object", SURFACE_OBJECT, "udf_h"), ("body", SURFACE_BODY, "udf_o")):
        sel = cloud["surface"] == surface
        out[f"{prefix}_points" if prefix == "object" else "body_vertices"] = xyz[sel]
        out[f"{prefix}_{dist}"] = cloud["distance"][sel].astype(np.float32)
        out[f"{prefix}_parts"] = cloud["part"][sel].astype(np.int64)
    return out


def _colour(rgba) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def markers_to_msg(stamp: int, frame_id: str, body: tuple[np.ndarray, np.ndarray] | None = None,
                   obj: tuple[np.ndarray, np.ndarray] | None = None,
                   contacts: np.ndarray | None = None) -> MarkerArray:
    """Meshes as TRIANGLE_LIST markers in the camera frame (no TF needed) and contacts as spheres.

    ``body``/``obj``: (vertices (V, 3) m, faces (F, 3)); ``contacts``: (N, 3) m. A marker
    that has nothing this frame is deleted, so a viewer never shows a stale one.
    """
    out = MarkerArray()
    parts = (("body", body, (0.55, 0.75, 0.95, 1.0)), ("object", obj, (0.95, 0.65, 0.3, 1.0)))
    for i, (ns, mesh, rgba) in enumerate(parts):
        m = Marker(header=header(stamp, frame_id), ns=ns, id=i)
        if mesh is None:
            m.action = Marker.DELETE
        else:
            verts, faces = mesh
            # One Point per vertex, listed once per corner: a vertex is in about six triangles,
            # and building the Points is most of a frame's markers.
            corners = [Point(x=x, y=y, z=z) for x, y, z in np.asarray(verts, float).tolist()]
            m.type, m.action = Marker.TRIANGLE_LIST, Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = 1.0
            m.color = _colour(rgba)
            m.points = [corners[i] for i in np.asarray(faces).reshape(-1).tolist()]
        out.markers.append(m)
    m = Marker(header=header(stamp, frame_id), ns="contacts", id=2)
    if contacts is None or len(contacts) == 0:
        m.action = Marker.DELETE
    else:
        m.type, m.action = Marker.SPHERE_LIST, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 0.03
        m.color = _colour((0.9, 0.1, 0.1, 1.0))
        m.points = [Point(x=x, y=y, z=z) for x, y, z in np.asarray(contacts, float).tolist()]
    out.markers.append(m)
    return out


# The decoder of each of a frame's topics (ingest's checked ``frame/*``), by its name there,
# for the stages that read them.
FRAME_DECODERS = {"image": image_from_msg, "camera_info": camera_info_from_msg,
                  "person_mask": lambda m: mask_from_msg(m, "person mask"),
                  "object_mask": lambda m: mask_from_msg(m, "object mask"), "keypoints": keypoints_from_msg}
