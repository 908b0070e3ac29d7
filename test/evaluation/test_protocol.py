import copy

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vistracker_ros.evaluation import EvaluationError, evaluate
from vistracker_ros.results import Results

SAMPLES = 2000


def transformed(results: Results, fn) -> Results:
    out = copy.deepcopy(results)
    for i, f in enumerate(out.frames):
        fn(i, f)
    return out


def test_identical_inputs_give_zero(anny_full, short_sequence):
    m = evaluate(short_sequence, short_sequence, samples=SAMPLES, body_model=anny_full).metrics
    for key in ("smpl_cd_w1", "obj_cd_w1", "smpl_cd_w10", "obj_cd_w10", "obj_rot_deg", "obj_transl_cm", "accel"):
        assert m[key] == pytest.approx(0.0, abs=1e-4), key
    assert m["frames"] == 12 and m["missing"] == 0


def test_independent_samples_of_the_same_meshes_score_the_metrics_own_noise(anny_full, short_sequence):
    m = evaluate(short_sequence, short_sequence, samples=SAMPLES, body_model=anny_full, prediction_seed=1).metrics
    more = evaluate(short_sequence, short_sequence, samples=4 * SAMPLES, body_model=anny_full, prediction_seed=1).metrics
    for key in ("smpl_cd_w1", "obj_cd_w1", "smpl_cd_w10", "obj_cd_w10"):
        assert 0.05 < m[key] < 4.0, (key, m[key])   # 2 000 samples: about 3 cm for a body
        assert more[key] < 0.7 * m[key], key   # it shrinks with the samples (about as 1/√n)
    assert m["obj_transl_cm"] == pytest.approx(0.0, abs=1e-6)


def test_a_rigid_transform_of_the_scene_is_aligned_away(anny_full, short_sequence):
    q = Rotation.from_rotvec([0.2, -0.4, 0.1])
    d = np.array([0.3, -0.1, 0.5])

    def move(i, f):
        f.body["global_orient"] = (q * Rotation.from_rotvec(f.body["global_orient"])).as_rotvec()
        f.body["transl"] = q.apply(f.body["transl"]) + d
        f.object_rotation = q.as_matrix() @ f.object_rotation
        f.object_translation = q.apply(f.object_translation) + d

    m = evaluate(transformed(short_sequence, move), short_sequence, samples=SAMPLES, body_model=anny_full).metrics
    # Zero up to float32 vertices 3 m from the camera (0.2 mm).
    for key in ("smpl_cd_w1", "obj_cd_w1", "smpl_cd_w10", "obj_cd_w10", "smpl_v2v_w10", "accel"):
        assert m[key] == pytest.approx(0.0, abs=0.02), key
    # Camera-frame object errors see the transform.
    assert m["obj_rot_deg"] == pytest.approx(np.degrees(np.linalg.norm([0.2, -0.4, 0.1])), abs=1e-3)
    assert m["obj_transl_cm"] > 10


def test_known_object_offset_and_rotation(anny_full, short_sequence):
    def shift(i, f):
        f.object_translation = f.object_translation + [0.0, 0.05, 0.0]
        f.object_rotation = Rotation.from_euler("z", 10.0, degrees=True).as_matrix() @ f.object_rotation

    m = evaluate(transformed(short_sequence, shift), short_sequence, samples=SAMPLES, body_model=anny_full).metrics
    assert m["obj_transl_cm"] == pytest.approx(5.0, abs=1e-4)
    assert m["obj_rot_deg"] == pytest.approx(10.0, abs=1e-4)
    assert m["obj_rot_sym_deg"] == pytest.approx(0.0, abs=1e-6)  # a ball
    # Alignment spreads the offset over the scene, so the object error is positive but under 2 × 5 cm.
    assert 0.5 < m["obj_cd_w1"] < 10.0


def test_translation_drift_scores_worse_at_w10_than_w1(anny_full, short_sequence):
    def drift(i, f):
        offset = np.array([0.0, 0.0, 0.5 * i / 11])  # 50 cm over the clip
        f.body["transl"] = f.body["transl"] + offset
        f.object_translation = f.object_translation + offset

    m = evaluate(transformed(short_sequence, drift), short_sequence, samples=SAMPLES, body_model=anny_full).metrics
    assert m["smpl_cd_w1"] < 0.5
    assert m["smpl_cd_w10"] > 4 * max(m["smpl_cd_w1"], 0.5)
    # Windows shorter than the clip absorb part of the drift.
    short = evaluate(transformed(short_sequence, drift), short_sequence, window_seconds=0.1,
                     samples=SAMPLES, body_model=anny_full).metrics
    assert m["smpl_cd_w1"] < short["smpl_cd_w10"] < m["smpl_cd_w10"]


def test_missing_frames_are_reported(anny_full, short_sequence):
    pred = copy.deepcopy(short_sequence)
    dropped = [pred.frames[i].name for i in (2, 7)]
    pred.frames = [f for f in pred.frames if f.name not in dropped]
    pred.frames[0].valid = False
    report = evaluate(pred, short_sequence, samples=SAMPLES, body_model=anny_full)
    assert report.metrics["frames"] == 9 and report.metrics["missing"] == 3
    assert set(report.missing_frames) == set(dropped) | {short_sequence.frames[0].name}


def test_frames_match_by_name_when_stamps_differ(anny_full, short_sequence):
    def restamp(i, f):
        f.stamp_ns += 10**12

    m = evaluate(transformed(short_sequence, restamp), short_sequence, samples=SAMPLES, body_model=anny_full).metrics
    assert m["frames"] == 12 and m["smpl_cd_w1"] == pytest.approx(0.0, abs=1e-4)


def test_mismatched_body_models_are_refused(short_sequence):
    pred = copy.deepcopy(short_sequence)
    pred.body_model = "smpl"
    with pytest.raises(EvaluationError, match="body model"):
        evaluate(pred, short_sequence)
