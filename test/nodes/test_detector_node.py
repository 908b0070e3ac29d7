"""The detector stage in the graph: a video file (images alone) tracked end to end, one result
per video frame with the video's timing; a bare camera's bad images reported, not fatal."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import Image, JointState

from vistracker_ros.data.behave import BehaveSequence, frame_name
from vistracker_ros.nodes.graph import GraphError, run_graph
from vistracker_ros.nodes.messages import image_to_msg, keypoints_from_msg, mask_from_msg
from vistracker_ros.nodes.sources import SourceError, video_frames
from vistracker_ros.nodes.stage import RELIABLE
from vistracker_ros.results import load_results

SMALL = {"prefit": {"window": 8, "stride": 4, "iterations": 5, "flush_after": 0.5}}


def _write_video(seq: BehaveSequence, path, fps: float = 30.0) -> None:
    first = seq.frame(0).image
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (first.shape[1], first.shape[0]))
    for i in range(len(seq)):
        writer.write(np.ascontiguousarray(seq.frame(i).image[..., ::-1]))
    writer.release()


def _box(mask: np.ndarray) -> str:
    ys, xs = np.nonzero(mask)
    return f"{xs.min()},{ys.min()},{xs.max() - xs.min() + 1},{ys.max() - ys.min() + 1}"


@pytest.mark.slow
@pytest.mark.parametrize("processes", [False, True])
def test_a_video_is_tracked_end_to_end_with_the_videos_timing(generated, tmp_path, processes):
    folder, _ = generated
    seq = BehaveSequence(folder)
    video = tmp_path / "clip.avi"
    _write_video(seq, video, fps=15.0)
    k = seq.intrinsics
    fov = math.degrees(2 * math.atan(k.width / (2 * k.fx)))
    summary = run_graph(f"video:{video}", out=tmp_path / "out.json", namespace=f"/video{int(processes)}",
                        processes=processes, parameters=SMALL,
                        drain_timeout=10.0, log=lambda *_: None, object_spec=seq.object_category,
                        object_box=_box(seq.frame(0).object_mask), fov_deg=fov)
    results = load_results(tmp_path / "out.json")
    assert summary.frames_in == summary.frames_out == len(seq), summary.text()
    assert summary.stages["detector"]["processed"] == str(len(seq)), summary.stages["detector"]
    # Stamped from the file's 15 frames/s: frame i at i / 15 s.
    assert [f.name for f in results.frames] == [frame_name(i / 15.0) for i in range(len(seq))]
    assert all(f.valid and f.body["transl"][2] > 0.5 for f in results.frames)
    # The object is tracked from the image alone, placed near the body as in the truth.
    gt = BehaveSequence(folder).ground_truth()
    assert all(f.object_rotation is not None for f in results.frames)
    gap = [np.linalg.norm((f.object_translation - f.body["transl"]) - (g.object_translation - g.body["transl"]))
           for f, g in zip(results.frames, gt.frames)]
    assert np.median(gap) < 0.3, gap
    assert not any(summary.lost.values()), summary.lost


def test_a_video_that_cannot_be_read_is_named(tmp_path):
    bad = tmp_path / "not_a_video.mp4"
    bad.write_bytes(b"this is no video")
    with pytest.raises(SourceError, match="not_a_video.mp4: OpenCV cannot open"):
        next(video_frames(bad))
    with pytest.raises(GraphError, match="does not exist"):
        run_graph(f"video:{tmp_path / 'missing.mp4'}", log=lambda *_: None)


def test_the_detector_node_answers_each_image_and_reports_a_bad_one(generated, ros_context, peer, spin_until):
    """Images alone in; masks and BODY_25 keypoints out with each image's stamp; an image of an
    unsupported encoding is counted on /diagnostics and the node goes on."""
    from vistracker_ros.nodes.detector_node import DetectorNode

    seq = BehaveSequence(generated[0])
    node = DetectorNode(context=ros_context, namespace="/det")
    p = peer(node, inputs={"image": (Image, "/det/camera/image_raw")}, output=(JointState, "/det/camera/keypoints"))
    masks, objects, keypoints = [], [], p.got
    p.node.create_subscription(Image, "/det/camera/person_mask", masks.append, RELIABLE)
    p.node.create_subscription(Image, "/det/camera/object_mask", objects.append, RELIABLE)
    try:
        assert spin_until(p.executor, lambda: p.connected() and node.connected(), timeout=20.0)
        bad = image_to_msg(seq.frame(0).image, 1, "camera")
        bad.encoding = "32FC1"
        p.pubs["image"].publish(bad)
        for i in range(3):
            f = seq.frame(i)
            p.pubs["image"].publish(image_to_msg(f.image, f.stamp_ns, "camera"))
        assert spin_until(p.executor, lambda: len(keypoints) >= 3 and len(objects) >= 3 and len(masks) >= 3,
                          timeout=30.0)
    finally:
        node.destroy_node()
    assert [m.header.stamp.nanosec + m.header.stamp.sec * 10**9 for m in keypoints] == \
        [seq.frame(i).stamp_ns for i in range(3)]
    kp, layout = keypoints_from_msg(keypoints[0])
    assert layout == "body25" and kp.shape == (25, 3) and (kp[:, 2] > 0.3).sum() >= 12
    person = mask_from_msg(masks[0])
    truth = seq.frame(0).person_mask
    assert (person & truth).sum() / (person | truth).sum() > 0.7
    assert not mask_from_msg(objects[0]).any()  # no box given: no object yet
    assert node.stats.frames_dropped == 1 and node.stats.noted["no object box yet: the object is not tracked"] == 3


@pytest.mark.slow
def test_demo_tracks_a_users_video_and_draws_a_strip(generated, tmp_path):
    from vistracker_ros.cli.main import main

    folder, _ = generated
    seq = BehaveSequence(folder)
    video = tmp_path / "mine.avi"
    _write_video(seq, video)
    out = tmp_path / "demo"
    assert main(["demo", "--video", str(video), "--object", seq.object_category, "--object-box",
                 _box(seq.frame(0).object_mask), "--out", str(out), "--frames", "16"]) == 0
    results = load_results(out / "results.json")
    assert len(results.frames) == len(seq) and all(f.valid for f in results.frames)
    strip = cv2.imread(str(out / "overlay.png"))
    h, w = seq.frame(0).image.shape[:2]
    assert strip.shape == (2 * h, 3 * w, 3)
    # The drawn body changes the frame where the person stands.
    first = cv2.cvtColor(seq.frame(0).image, cv2.COLOR_RGB2BGR).astype(int)
    person = seq.frame(0).person_mask
    assert np.abs(strip[:h, :w].astype(int) - first)[person].mean() > 10
