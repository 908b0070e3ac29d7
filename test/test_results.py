import json

import numpy as np
import pytest

from vistracker_ros.results import ResultsError, load_results, save_results


def test_round_trip_keeps_every_field(tmp_path, short_sequence):
    path = save_results(short_sequence, tmp_path / "out")
    assert path.name == "results.json"
    back = load_results(tmp_path / "out")
    assert back.body_model == "anny" and back.object_category == "basketball" and back.fps == 30.0
    assert [f.name for f in back.frames] == [f.name for f in short_sequence.frames]
    for a, b in zip(short_sequence.frames, back.frames):
        assert a.stamp_ns == b.stamp_ns and b.valid
        for key in a.body:
            np.testing.assert_allclose(b.body[key], a.body[key], atol=1e-6)
        np.testing.assert_allclose(b.object_rotation, a.object_rotation, atol=1e-8)
        np.testing.assert_allclose(b.object_translation, a.object_translation, atol=1e-6)
        assert b.object_visibility == a.object_visibility


def test_new_bodies_replace_the_old_and_leave_the_rest(short_sequence):
    arrays = short_sequence.stacked_body()
    arrays["transl"] = arrays["transl"] + 1.0
    moved = short_sequence.with_bodies(arrays)
    assert moved.body_model == short_sequence.body_model and len(moved.frames) == len(short_sequence.frames)
    for a, b, t in zip(short_sequence.frames, moved.frames, arrays["transl"]):
        np.testing.assert_array_equal(b.body["transl"], t)
        assert not np.allclose(a.body["transl"], t)          # the original is left as it was
        assert b.name == a.name and b.stamp_ns == a.stamp_ns and b.object_rotation is a.object_rotation


def _doc(tmp_path, short_sequence):
    save_results(short_sequence, tmp_path / "r.json")
    return json.loads((tmp_path / "r.json").read_text())


def test_errors_name_file_and_frame(tmp_path, short_sequence):
    doc = _doc(tmp_path, short_sequence)
    doc["frames"][3]["body"]["transl"] = [0.0, float("nan"), 1.0]
    (tmp_path / "nan.json").write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match=r"nan.json frame 3 \(t0000.100\) body.transl: holds NaN"):
        load_results(tmp_path / "nan.json")
    doc = _doc(tmp_path, short_sequence)
    doc["frames"][1]["object"]["rotation"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    (tmp_path / "rot.json").write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match="frame 1 .* not a rotation"):
        load_results(tmp_path / "rot.json")
    (tmp_path / "other.json").write_text('{"frames": []}')
    with pytest.raises(ResultsError, match="not a vistracker-results file"):
        load_results(tmp_path / "other.json")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="empty holds no results file"):
        load_results(tmp_path / "empty")


def test_invalid_frames_may_lack_a_pose(tmp_path, short_sequence):
    doc = _doc(tmp_path, short_sequence)
    doc["frames"][0].update(valid=False, body=None, object=None)
    (tmp_path / "r.json").write_text(json.dumps(doc))
    back = load_results(tmp_path / "r.json")
    assert not back.frames[0].valid and back.frames[0].body is None
