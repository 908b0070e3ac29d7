"""Our encodings in standard messages: round trips, and bad messages named for what is wrong."""
from __future__ import annotations

import numpy as np
import pytest

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.nodes.messages import (MessageError, camera_info_from_msg, camera_info_to_msg, image_from_msg,
                                           image_to_msg, keypoints_from_msg, keypoints_to_msg, mask_from_msg,
                                           mask_to_msg, markers_to_msg)


def test_image_mask_and_camera_info_round_trip():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    msg = image_to_msg(image, 5, "cam")
    np.testing.assert_array_equal(image_from_msg(msg), image)
    msg.encoding, msg.data = "bgr8", image[..., ::-1].tobytes()
    np.testing.assert_array_equal(image_from_msg(msg), image)
    mask = rng.random((48, 64)) > 0.5
    np.testing.assert_array_equal(mask_from_msg(mask_to_msg(mask, 5, "cam")), mask)
    k = CameraIntrinsics(500.0, 510.0, 31.5, 24.0, 64, 48)
    assert camera_info_from_msg(camera_info_to_msg(k, 5, "cam")) == k


def test_keypoints_round_trip_in_every_layout():
    rng = np.random.default_rng(1)
    for layout, n in (("body25", 25), ("coco17", 17), ("mediapipe33", 33)):
        kp = np.column_stack([rng.uniform(0, 640, n), rng.uniform(0, 480, n), rng.uniform(0, 1, n)])
        back, found = keypoints_from_msg(keypoints_to_msg(kp, layout, 7, "cam"))
        assert found == layout
        np.testing.assert_allclose(back, kp)


def test_bad_messages_say_what_is_wrong():
    msg = image_to_msg(np.zeros((4, 6, 3), np.uint8), 0, "cam")
    msg.encoding = "16UC1"
    with pytest.raises(MessageError, match="encoding '16UC1'"):
        image_from_msg(msg)
    short = image_to_msg(np.zeros((4, 6, 3), np.uint8), 0, "cam")
    short.data = bytes(10)
    with pytest.raises(MessageError, match="holds 10 bytes"):
        image_from_msg(short)
    with pytest.raises(MessageError, match="masks are mono8"):
        mask_from_msg(image_to_msg(np.zeros((4, 6, 3), np.uint8), 0, "cam"))
    kp = np.ones((25, 3)) * 0.5
    kp[3, 0] = np.nan
    with pytest.raises(MessageError, match="NaN .* right_elbow"):
        keypoints_from_msg(keypoints_to_msg(kp, "body25", 0, "cam"))
    odd = keypoints_to_msg(np.ones((25, 3)) * 0.5, "body25", 0, "cam")
    odd.name[0] = "snout"
    with pytest.raises(MessageError, match="match no layout"):
        keypoints_from_msg(odd)


def test_markers_carry_the_meshes_in_the_camera_frame():
    verts = np.array([[0, 0, 2.0], [1, 0, 2.0], [0, 1, 2.0], [1, 1, 2.0]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    msg = markers_to_msg(9, "cam", body=(verts, faces), contacts=np.array([[0.5, 0.5, 2.0]]))
    body, obj, contacts = msg.markers
    assert body.ns == "body" and body.type == body.TRIANGLE_LIST and len(body.points) == 6
    assert body.points[4].x == 1.0 and body.header.frame_id == "cam" and body.header.stamp.nanosec == 9
    assert obj.action == obj.DELETE and len(contacts.points) == 1
    # Corners share their vertex's Point: what goes on the wire is still every corner.
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    sent = deserialize_message(serialize_message(msg), MarkerArray).markers[0].points
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in sent], verts[faces.reshape(-1)])


def test_contacts_round_trip_and_a_foreign_cloud_is_refused():
    from sensor_msgs.msg import PointCloud2

    from vistracker_ros.nodes.messages import contacts_from_msg, contacts_to_msg
    from vistracker_ros.objects.contacts import Contacts

    rng = np.random.default_rng(0)
    c = Contacts(rng.normal(0, 1, (7, 3)), rng.normal(0, 1, (7, 3)), rng.integers(0, 14, 7),
                 rng.uniform(-0.01, 0.02, 7), np.zeros(100))
    msg = contacts_to_msg(c, 5, "cam")
    back = contacts_from_msg(msg)
    assert msg.width == 7 and msg.header.frame_id == "cam"
    np.testing.assert_allclose(back["body_points"], c.body_points, atol=1e-6)
    np.testing.assert_allclose(back["object_points"], c.object_points, atol=1e-6)
    np.testing.assert_allclose(back["distances"], c.distances, atol=1e-7)
    np.testing.assert_array_equal(back["parts"], c.parts)
    with pytest.raises(MessageError, match="fields"):
        contacts_from_msg(PointCloud2(fields=msg.fields[:3], point_step=12, width=7, height=1, data=bytes(84)))
    short = contacts_to_msg(c, 5, "cam")
    short.data = bytes(msg.data)[:64]
    with pytest.raises(MessageError, match="bytes"):
        contacts_from_msg(short)


def test_sif_net_points_round_trip_with_their_surface():
    from types import SimpleNamespace

    from vistracker_ros.nodes.messages import sif_points_from_msg, sif_points_to_msg

    rng = np.random.default_rng(1)
    out = SimpleNamespace(object_points=rng.normal(0, 1, (5, 3)), object_udf_h=rng.uniform(0, 0.1, 5),
                          object_parts=rng.integers(0, 14, 5), human_points=rng.normal(0, 1, (9, 3)),
                          human_udf_o=rng.uniform(0, 0.1, 9))
    body_parts = rng.integers(0, 14, 9)
    back = sif_points_from_msg(sif_points_to_msg(out, body_parts, 7, "cam"))
    np.testing.assert_allclose(back["object_points"], out.object_points, atol=1e-6)
    np.testing.assert_allclose(back["body_vertices"], out.human_points, atol=1e-6)
    np.testing.assert_allclose(back["object_udf_h"], out.object_udf_h, atol=1e-7)
    np.testing.assert_allclose(back["body_udf_o"], out.human_udf_o, atol=1e-7)
    np.testing.assert_array_equal(back["object_parts"], out.object_parts)
    np.testing.assert_array_equal(back["body_parts"], body_parts)
    out.object_points[2, 1] = np.nan
    with pytest.raises(MessageError, match="NaN"):
        sif_points_from_msg(sif_points_to_msg(out, body_parts, 7, "cam"))
