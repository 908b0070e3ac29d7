"""The BEHAVE layout: writer → reader round trip, real-BEHAVE conventions, and clear errors."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from vistracker_ros.data.behave import BehaveSequence, SequenceError, frame_name
from vistracker_ros.geometry import KINECT_K1


def test_round_trip_returns_the_ground_truth(generated):
    folder, _ = generated
    seq = BehaveSequence(folder)
    gt = seq.ground_truth()
    assert len(seq) == len(gt.frames) == 16
    assert seq.frames == [f.name for f in gt.frames]
    assert seq.object_category == "boxmedium" and seq.fps == 30.0
    raw = json.loads((folder / "gt.json").read_text())
    for f, d in zip(gt.frames, raw["frames"]):
        np.testing.assert_allclose(f.object_rotation, d["object"]["rotation"])
        np.testing.assert_allclose(f.body["body_pose"], d["body"]["body_pose"])
        assert seq.frame(0).stamp_ns == 0
    assert frame_name(3.4333) == "t0003.433"


def _as_real_behave(src, dst):
    """Rewrite a generated sequence the way BEHAVE ships it: jpg masks, obj_mask, no intrinsics."""
    shutil.copytree(src, dst)
    (dst / "info.json").write_text(json.dumps({"cat": "boxmedium"}))
    for frame in (p for p in dst.iterdir() if p.is_dir()):
        for stem in ("person_mask", "obj_rend_mask"):
            mask = cv2.imread(str(frame / f"k1.{stem}.png"), cv2.IMREAD_GRAYSCALE)
            (frame / f"k1.{stem}.png").unlink()
            name = "obj_mask" if stem == "obj_rend_mask" else stem
            cv2.imwrite(str(frame / f"k1.{name}.jpg"), mask)
        (frame / "k1.obj_rend_full.png").unlink()


def test_reads_real_behave_conventions(generated, tmp_path):
    folder, _ = generated
    real = tmp_path / "Date01_Sub01_boxmedium_hand"
    _as_real_behave(folder, real)
    seq = BehaveSequence(real)
    ours = BehaveSequence(folder)
    assert seq.object_category == "boxmedium"
    k = KINECT_K1.scaled(320, 240)
    assert (seq.intrinsics.fx, seq.intrinsics.cx, seq.intrinsics.width) == (k.fx, k.cx, 320)
    a, b = seq.frame(5), ours.frame(5)
    assert a.object_full_mask is None
    # JPEG masks differ from the PNG ones only at a few edge pixels.
    assert (a.person_mask ^ b.person_mask).sum() <= 0.02 * b.person_mask.sum() + 2
    assert (a.object_mask ^ b.object_mask).sum() <= 0.05 * b.object_mask.sum() + 2
    np.testing.assert_allclose(a.keypoints, b.keypoints)


def test_errors_name_the_frame_and_file(generated, tmp_path):
    folder, _ = generated
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    seq = BehaveSequence(broken)
    name = seq.frames[3]
    (broken / name / "k1.person_mask.png").unlink()
    with pytest.raises(SequenceError, match=f"{name}.*person_mask"):
        seq.frame(3)
    (broken / name / "k1.person_mask.png").write_bytes(b"not an image")
    with pytest.raises(SequenceError, match=f"k1.person_mask.png: unreadable mask \\(frame {name}\\)"):
        seq.frame(3)
    (broken / seq.frames[4] / "k1.color.json").write_text('{"body_joints": [1, 2]}')
    with pytest.raises(SequenceError, match=f"k1.color.json.*frame {seq.frames[4]}"):
        seq.frame(4)
    seq.frame(5)  # the other frames still read
    with pytest.raises(SequenceError, match="no frame folders"):
        BehaveSequence(tmp_path)
