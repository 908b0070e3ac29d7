"""The built-in detectors: MediaPipe Pose on a real photograph against the given OpenPose
keypoints and mask, its BODY_25 mapping on a body's exact keypoints, and the object mask
tracker on a rendered sequence."""
from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from vistracker_ros.body.layouts import layout_names
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.evaluation import mask_iou
from vistracker_ros.detection import DetectorError, ObjectMaskTracker, PersonDetector, body25_from_mediapipe, parse_box

REAL = Path(__file__).resolve().parents[3] / "shared" / "real_samples" / "coco_basketball"


@pytest.mark.skipif(not REAL.exists(), reason="the shared real sample is not here")
def test_the_detector_on_a_real_photograph_agrees_with_openpose_and_the_given_mask():
    rgb = cv2.imread(str(REAL / "k1.color.jpg"))[..., ::-1].copy()
    given = cv2.imread(str(REAL / "k1.person_mask.jpg"), cv2.IMREAD_GRAYSCALE) > 127
    openpose = np.asarray(json.loads((REAL / "k1.color.json").read_text())["body_joints"]).reshape(25, 3)
    detector = PersonDetector(video=False)
    person = detector(rgb)
    detector.close()
    assert person is not None and person.keypoints.shape == (25, 3) and person.landmarks.shape == (33, 3)
    assert person.mask.shape == given.shape
    assert mask_iou(person.mask, given) >= 0.8
    ys = np.nonzero(given.any(1))[0]
    height = ys.max() - ys.min()
    both = (openpose[:, 2] > 0.3) & (person.keypoints[:, 2] > 0.3)
    assert both.sum() >= 12
    err = np.linalg.norm(person.keypoints[both, :2] - openpose[both, :2], axis=1) / height
    assert np.median(err) < 0.05, np.round(err, 3)


def test_no_person_is_none_and_a_wrong_image_is_named():
    detector = PersonDetector(video=False)
    assert detector(np.full((240, 320, 3), 128, np.uint8)) is None
    with pytest.raises(DetectorError, match="uint8 RGB"):
        detector(np.zeros((240, 320), np.uint8))
    detector.close()


def test_body25_from_mediapipe_matches_the_body_models_own_body25(anny_fitting):
    """Both layouts are entries of one keypoint bank: MediaPipe's 33 on a posed body, mapped,
    are the body's BODY_25 (but for the small toes, which MediaPipe lacks)."""
    model = anny_fitting
    torch.manual_seed(0)
    params = model.rest_params(1)
    params.body_pose = 0.3 * torch.randn_like(params.body_pose)
    output = model.forward(params)
    mp = model.keypoints(output, "mediapipe33")[0, :, :2].numpy()
    b25 = model.keypoints(output, "body25")[0, :, :2].numpy()
    mapped = body25_from_mediapipe(np.concatenate([mp, np.full((33, 1), 0.9)], 1))
    names = layout_names("body25")
    has = np.array(["small_toe" not in n for n in names])
    assert np.abs(mapped[has, :2] - b25[has]).max() < 1e-5
    assert (mapped[has, 2] == 0.9).all() and (mapped[~has, 2] == 0).all()
    outside = body25_from_mediapipe(np.concatenate([mp * 1000 + 5000, np.ones((33, 1))], 1), (640, 480))
    assert (outside[:, 2] == 0).all()


@pytest.mark.parametrize("refine", ["grabcut", "learned"])
def test_the_object_mask_tracker_follows_a_rendered_object(generated, refine):
    from vistracker_ros.detection.segmenter import load_segmenter

    seq = BehaveSequence(generated[0])
    first = seq.frame(0)
    ys, xs = np.nonzero(first.object_mask)
    segmenter = load_segmenter() if refine == "learned" else None
    tracker = ObjectMaskTracker(segmenter=segmenter)
    tracker.start(box=(xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    ious = []
    for i in range(len(seq)):
        frame = seq.frame(i)
        track = tracker.track(frame.image, frame.person_mask)
        assert track.mask.shape == frame.object_mask.shape
        ious.append(mask_iou(track.mask, frame.object_mask))
    # GrabCut on this box of about 330 pixels (320×240) keeps 0.75 of it for a while, then
    # 0.6: on the data before 2026-12-25 from frame 11 on, since then from frame 6 (the box
    # held moves a few millimetres otherwise); the learned refiner holds more.
    assert np.median(ious) >= (0.7 if refine == "learned" else 0.6) and min(ious) >= 0.55, np.round(ious, 2)
    # Seeded and deterministic: a second run gives the same masks.
    again = ObjectMaskTracker(segmenter=segmenter)
    again.start(box=(xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    twice = [again.track(seq.frame(i).image, seq.frame(i).person_mask).mask for i in range(3)]
    once = ObjectMaskTracker(segmenter=segmenter)
    once.start(box=(xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    assert all((once.track(seq.frame(i).image, seq.frame(i).person_mask).mask == twice[i]).all() for i in range(3))


def test_the_segmenter_learns_a_generated_objects_mask_from_a_perturbed_earlier_one(generated_split, tmp_path, capsys):
    """A few steps of `vistracker train segmenter` on one short sequence: the object's masks from
    the perturbed masks of earlier frames, better than those priors themselves."""
    from vistracker_ros.detection.segmenter import MaskSegmenter, crop_box, load_segmenter, perturbed_prior

    from vistracker_ros.cli.main import main

    out = tmp_path / "seg.pt"
    assert main(["train", "segmenter", "--data", str(generated_split), "--val", str(generated_split), "--out", str(out),
                 "--every", "1", "--iterations", "120"]) == 0
    said = capsys.readouterr().out
    samples, iou = re.search(r"samples (\d+), val iou ([0-9.]+)", said).groups()
    assert int(samples) >= 8 and float(iou) >= 0.6, said
    net = load_segmenter(out)
    assert isinstance(net, MaskSegmenter)
    seq = BehaveSequence(next(generated_split.iterdir()))
    rng = np.random.default_rng(3)
    gains = []
    for t in range(7, len(seq), 3):
        f, before = seq.frame(t), seq.frame(t - 1).object_mask
        prior = perturbed_prior(before, rng)
        mask = net.segment(f.image, prior, f.person_mask)
        assert mask.shape == f.object_mask.shape
        gains.append(mask_iou(mask, f.object_mask) - mask_iou(prior, f.object_mask))
    assert np.mean(gains) > 0, gains
    assert crop_box(np.zeros((4, 4), bool)) is None
    assert not net.segment(seq.frame(0).image, np.zeros((240, 320), bool), seq.frame(0).person_mask).any()


def test_a_bad_box_or_no_start_is_named():
    with pytest.raises(DetectorError, match="outside the 640x480 image"):
        parse_box("700,10,20,20", (640, 480))
    with pytest.raises(DetectorError, match="x,y,w,h"):
        parse_box("1,2,3")
    with pytest.raises(DetectorError, match="no start"):
        ObjectMaskTracker().track(np.zeros((10, 10, 3), np.uint8))


@pytest.mark.slow
def test_bench_detector_scores_a_split_writes_a_detected_copy_and_resumes(generated, generated_split, tmp_path):
    """The detected copy is a sequence the prefit reads; the prefit's CD on it is beside the engine's."""
    from vistracker_ros.cli.main import main

    folder, split = generated[0], generated_split
    out = tmp_path / "out"
    args = ["bench", "detector", "--data", str(split), "--out", str(out), "--prefit"]
    if REAL.exists():
        args += ["--real", str(REAL)]
    assert main(args) == 0
    report = json.loads((out / "detector_bench.json").read_text())
    m = report["median"]
    assert m["person_found"] == 1.0 and m["person_iou_median"] > 0.8 and m["object_iou_median_visible"] > 0.5
    assert 0 < m["detector_ms"] < 1000 and 0 < m["keypoint_error_median"] < 0.15
    copy = BehaveSequence(out / "detected" / folder.name)
    assert len(copy) == 16 and copy.keypoints().shape == (16, 25, 3)
    # MediaPipe's own landmarks beside them: their BODY_25 mapping is the keypoints written.
    landmarks = copy.keypoints("mediapipe33")
    assert landmarks.shape == (16, 33, 3) and (landmarks[..., 2] > 0.5).sum() > 16 * 20
    mapped = np.stack([body25_from_mediapipe(lm, (320, 240)) for lm in landmarks])
    np.testing.assert_allclose(mapped, copy.keypoints(), atol=1e-9)
    engine, detector = report["prefit"]["engine"], report["prefit"]["detector"]
    assert 0 < engine["smpl_cd_w10"] and 0 < detector["smpl_cd_w10"] < 5 * engine["smpl_cd_w10"]
    if REAL.exists():
        assert report["real"]["person_iou"] >= 0.8 and report["real"]["keypoint_error_median"] < 0.05
        plain, filled = report["real_prefit"]
        assert filled["body_iou"] > plain["body_iou"]
    before = (out / "detected" / folder.name / "detector.json").stat().st_mtime_ns
    assert main(args) == 0
    assert (out / "detected" / folder.name / "detector.json").stat().st_mtime_ns == before


def test_bench_detector_starts_the_object_where_it_first_shows(generated, tmp_path):
    """A sequence that opens with the object hidden: its tracking starts from the first frame
    with a true object mask; the frames before it get empty masks, none is lost."""
    import shutil

    from vistracker_ros.detection.benchmark import detect_sequence

    copy = tmp_path / "hidden_first"
    shutil.copytree(generated[0], copy)
    first = BehaveSequence(copy).frames[:2]
    for name in first:
        path = copy / name / "k1.obj_rend_mask.png"
        cv2.imwrite(str(path), np.zeros_like(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)))
    doc = detect_sequence(copy, tmp_path / "out" / copy.name, frames=6, progress=lambda *_: None)
    assert doc["frames"] == 6
    detected = BehaveSequence(tmp_path / "out" / copy.name)
    masks = [detected.frame(i).object_mask for i in range(6)]
    assert not masks[0].any() and not masks[1].any() and all(m.any() for m in masks[2:])


def test_a_lost_object_is_reseeded_from_the_tracked_pose(generated):
    from vistracker_ros.detection import DetectionInput, DetectionStream
    from vistracker_ros.detection.stream import RESEEDED
    from vistracker_ros.objects import load_template

    seq = BehaveSequence(generated[0])
    gt = seq.ground_truth()
    first = seq.frame(0)
    ys, xs = np.nonzero(first.object_mask)
    tracker = ObjectMaskTracker()
    tracker.start(box=(xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    stream = DetectionStream(PersonDetector(video=False), tracker, load_template(seq.object_category))
    stream.detect(DetectionInput(first.image))
    # A frame of nothing loses the object; the next comes with the tracked pose and the camera.
    blank = stream.detect(DetectionInput(np.zeros_like(first.image)))
    assert "object lost" in blank.notes and tracker.lost_frames == 1
    f, g = seq.frame(8), gt.frames[8]
    again = stream.detect(DetectionInput(f.image, object_pose=(g.object_rotation, g.object_translation),
                                         intrinsics=seq.intrinsics))
    assert RESEEDED in again.notes and "object lost" not in again.notes
    # (GrabCut keeps 0.6 of this small box from frame 6 on: see the tracker's test above)
    assert mask_iou(again.object_mask, f.object_mask) > 0.55
    # Without a pose the same loss is not undone from the template.
    tracker.start(box=(xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    stream.detect(DetectionInput(first.image))
    stream.detect(DetectionInput(np.zeros_like(first.image)))
    assert RESEEDED not in stream.detect(DetectionInput(f.image)).notes


def test_the_stream_returns_each_frame_once_in_order_a_frame_late_as_detected_one_at_a_time(generated):
    """MediaPipe on a frame overlaps the mask tracker on the frame before: the same detections."""
    from vistracker_ros.detection import DetectionInput, DetectionStream, DetectorError

    seq = BehaveSequence(generated[0])
    frames = [seq.frame(i) for i in range(6)]
    ys, xs = np.nonzero(frames[0].object_mask)
    box = (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
    inputs = [DetectionInput(f.image, object_box=box if i == 0 else None) for i, f in enumerate(frames)]
    alone = DetectionStream(PersonDetector(video=True), ObjectMaskTracker())
    expected = [alone.detect(x) for x in inputs]
    alone.close()
    stream = DetectionStream(PersonDetector(video=True), ObjectMaskTracker())
    out = []
    for i, x in enumerate(inputs):
        got = stream.push(i, x)
        assert [s for s, _ in got] == ([] if i == 0 else [i - 1]) and stream.pending == 1
        out += got
    with pytest.raises(DetectorError, match="uint8 RGB"):      # a bad frame: its own error, nothing held lost
        stream.push(99, DetectionInput(np.zeros((4, 4), np.float32)))
    out += stream.flush()
    stream.close()
    assert [s for s, _ in out] == list(range(6)) and stream.pending == 0
    for (_, d), e in zip(out, expected):
        assert np.array_equal(d.object_mask, e.object_mask) and np.array_equal(d.person_mask, e.person_mask)
        assert np.allclose(d.keypoints, e.keypoints) and d.notes == e.notes
        assert d.person_ms > 0 and d.object_ms > 0


def test_facing_labels_and_the_side_swap():
    from vistracker_ros.detection.facing import facing_labels, labels_face_camera, unmirror

    # The canonical body (y up, facing +z) upright in the camera frame (y down) faces the camera
    # when turned by π about x, and turns its back to it when turned by π about z.
    cos = facing_labels(np.array([[np.pi, 0, 0], [0, 0, np.pi]]), np.array([[0.0, 0.0, 3.0], [0.5, 0.0, 3.0]]))
    assert cos[0] > 0.99 and cos[1] < -0.95
    k = np.zeros((25, 3))
    k[:, 2] = 1.0
    k[:, 1] = np.linspace(100, 300, 25)
    k[2, 0], k[5, 0] = 200, 260                     # right shoulder left of the left one: facing
    assert labels_face_camera(k)
    k[2, 0], k[5, 0] = 260, 200
    assert not labels_face_camera(k)
    lm = np.arange(99, dtype=float).reshape(33, 3)
    names = layout_names("mediapipe33")
    swapped = unmirror(lm)
    assert np.array_equal(swapped[names.index("left_shoulder")], lm[names.index("right_shoulder")])
    assert np.array_equal(swapped[names.index("nose")], lm[names.index("nose")])
    assert np.array_equal(unmirror(swapped), lm)


def test_the_facing_check_swaps_the_sides_only_of_a_person_it_sees_turned_away(generated):
    """The shipped classifier tells the generated frames' facing apart; MediaPipe's sides are
    swapped only where it says 'turned away' and the labels say 'facing the camera'."""
    from vistracker_ros.detection import DetectionInput, DetectionStream, PersonDetection
    from vistracker_ros.detection.facing import (FacingCheck, facing_crop, facing_labels, labels_face_camera,
                                                 load_facing, unmirror)
    from vistracker_ros.detection.stream import UNMIRRORED

    facing = load_facing()
    seq = BehaveSequence(generated[0])
    gt = seq.ground_truth().frames
    # The shipped weights on the generated frames (the engine's keypoints and masks).
    right = total = 0
    for i in range(0, len(seq), 2):
        f = seq.frame(i)
        cos = facing_labels(np.asarray(gt[i].body["global_orient"])[None], np.asarray(gt[i].body["transl"])[None])[0]
        p = facing.p_away(f.image, f.person_mask, f.keypoints)
        if p is None or abs(cos) < 0.3:
            continue
        total += 1
        right += (p > 0.5) == (cos < 0)
    assert total >= 5 and right / total >= 0.8, (right, total)
    assert facing_crop(seq.frame(0).image, seq.frame(0).person_mask, np.zeros((25, 3))) is None
    # The stream with the check on the generated frames, which MediaPipe labels as turned away:
    # nothing swapped, the same detections.
    frames = [seq.frame(i) for i in range(0, len(seq), 6)]
    plain = DetectionStream(PersonDetector(video=False))
    checked = DetectionStream(PersonDetector(video=False), facing=FacingCheck(facing, every=1))
    for f in frames:
        a, b = plain.detect(DetectionInput(f.image)), checked.detect(DetectionInput(f.image))
        assert not labels_face_camera(a.keypoints)
        assert UNMIRRORED not in b.notes and np.allclose(b.keypoints, a.keypoints)
    plain.close()
    checked.close()
    # Landmarks that face the camera: a head that says 'turned away' swaps them, one that says
    # 'facing' leaves them; landmarks turned away are never swapped.
    person = PersonDetector(video=False)(frames[0].image)
    h, w = frames[0].image.shape[:2]
    front = PersonDetection(unmirror(person.landmarks), body25_from_mediapipe(unmirror(person.landmarks), (w, h)),
                            person.mask)
    assert labels_face_camera(front.keypoints)
    with torch.no_grad():
        facing.head.weight.zero_()
        facing.head.bias.fill_(10.0)
    check = FacingCheck(facing, every=1)
    back = check(frames[0].image, front)
    assert np.allclose(back.landmarks, person.landmarks) and np.allclose(back.keypoints, person.keypoints)
    assert check(frames[0].image, person) is None
    with torch.no_grad():
        facing.head.bias.fill_(-10.0)
    assert check(frames[0].image, front) is None
    # In a stream one run's probability stands for the frames up to the next run.
    lazy = FacingCheck(facing, every=3)
    assert lazy(frames[0].image, front) is None
    with torch.no_grad():
        facing.head.bias.fill_(10.0)
    assert lazy(frames[0].image, front) is None and lazy(frames[0].image, front) is None
    assert lazy(frames[0].image, front) is not None
