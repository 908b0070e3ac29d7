"""The joint optimisation's object stage on small cases built by hand: each term lowers its own
residual, the silhouette leaves person pixels alone, contacts pull, and the SMPL-T world's
scale is recovered from the template's size."""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.joint_optimisation.evidence import FrameEvidence, MaskEvidence
from vistracker_ros.joint_optimisation.object_stage import (ObjectStageConfig, fit_object, hull_points, in_reach,
                                                             template_samples)
from vistracker_ros.objects import load_template
from vistracker_ros.prefit.ground import floor_normal
from vistracker_ros.sifnet.floor import FloorPlane

K = CameraIntrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
T = 6
OFF = ObjectStageConfig(w_field=0.0, w_silhouette=0.0, w_accel=0.0, w_rotation=0.0, w_contact=0.0, w_touch=0.0, w_floor=0.0,
                        w_upright=0.0, fit_scale=False, iterations=150)


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """These fits at one thread, as they were tuned; the tests after them get torch's count back."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def track():
    """A medium box turning and sliding 2.5 m in front of the camera: template, rotations (T, 3, 3),
    translations (T, 3) and its rendered masks (T, H, W)."""
    template = load_template("boxmedium")
    rot = Rotation.from_rotvec(np.outer(np.linspace(0, 0.5, T), [0.2, 1, 0.1])).as_matrix() @ \
        Rotation.from_rotvec([0.3, 0.2, 0]).as_matrix()
    transl = np.stack([np.linspace(-0.2, 0.2, T), np.full(T, 0.1), np.full(T, 2.5)], 1)
    masks = []
    for r, t in zip(rot, transl):
        uv = (template.posed(r, t) @ K.matrix().T)
        uv = uv[:, :2] / uv[:, 2:]
        m = np.zeros((K.height, K.width), np.uint8)
        for f in template.faces:
            cv2.fillConvexPoly(m, np.round(uv[f]).astype(np.int32), 1)
        masks.append(m > 0)
    return template, rot, transl, np.stack(masks)


def _evidence(template, rot, transl, masks=None, person=None, scale=1.0, vis=0.9, n=200):
    pts = template_samples(template, 1000, seed=7)
    rng = np.random.default_rng(3)
    out = []
    for i in range(T):
        sif = (pts[rng.choice(len(pts), n, replace=False)] @ rot[i].T + transl[i]) * scale
        mask = None
        if masks is not None:
            p = None if person is None else person[i]
            mask = MaskEvidence.of(masks[i] & ~(p if p is not None else False), p)
        z3, z = np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
        out.append(FrameEvidence(vis, sif.astype(np.float32), np.full(n, 0.5, np.float32), np.zeros(n, np.int64),
                                 z3, z, np.zeros(0, np.int64), mask, K))
    return out


def _with_hand(template, evidence, rot, transl, body_offset=(0.0, 0.0, 0.0)):
    """A hand on the box: body vertices on 30 of the stage's own template samples (moved by
    ``body_offset``, m), which SIF-Net (its points there) predicts in contact, part 5 on both sides."""
    hand = template_samples(template, OFF.samples)[::10]
    for i, e in enumerate(evidence):
        touch = (hand @ rot[i].T + transl[i]).astype(np.float32)
        e.object_points = np.concatenate([touch, e.object_points])
        e.object_udf_h = np.concatenate([np.full(len(touch), 0.01, np.float32), e.object_udf_h])
        e.object_parts = np.concatenate([np.full(len(touch), 5), e.object_parts])
        e.body_vertices = (touch + np.asarray(body_offset, np.float32)).astype(np.float32)
        e.body_parts, e.body_udf_o = np.full(len(touch), 5), np.full(len(touch), 0.01, np.float32)
    return evidence


def _hand_alone(template, rot, transl, body_offset=(0.0, 0.0, 0.0)):
    """``_with_hand``'s, as in a lift: SIF-Net puts none of its object points in contact (human
    distance 0.5 m) and the hand's vertices on the surface (object distance 0)."""
    ev = _with_hand(template, _evidence(template, rot, transl), rot, transl, body_offset)
    for e in ev:
        e.object_udf_h = np.full(len(e.object_udf_h), 0.5, np.float32)
        e.body_udf_o = np.zeros(len(e.body_udf_o), np.float32)
    return ev


FLOOR = FloorPlane(floor_normal(15.0), -1.4)   # 1.4 m below a camera looking 15° down


def _lowest(template, rot, transl):
    """(T,) the height of each frame's lowest point (of the template's hull) above FLOOR, metres."""
    hull = hull_points(template)
    return np.array([FLOOR.heights(hull @ r.T + t).min() for r, t in zip(rot, transl)])


def _resting(template, rot):
    """(T, 3) translations 2.6–3.0 m ahead that set each frame's lowest point (at ``rot``) on FLOOR."""
    ahead = np.stack([np.linspace(-0.3, 0.3, T), np.zeros(T), np.linspace(2.6, 3.0, T)], 1)
    return ahead - _lowest(template, rot, ahead)[:, None] * FLOOR.normal


def _errors(fit, rot, transl):
    ang = np.degrees(Rotation.from_matrix(np.swapaxes(fit.rotation, 1, 2) @ rot).magnitude())
    return ang.max(), 100 * np.linalg.norm(fit.translation - transl, axis=1).max()


def _start(rot, transl, angle=0.12, shift=0.04, seed=0):
    rng = np.random.default_rng(seed)
    n = len(rot)
    return rot @ Rotation.from_rotvec(rng.normal(0, angle, (n, 3))).as_matrix(), transl + rng.normal(0, shift, (n, 3))


def test_the_field_term_brings_the_template_onto_sif_nets_points(track):
    template, rot, transl, _ = track
    r0, t0 = _start(rot, transl)
    fit = fit_object(template, _evidence(template, rot, transl), r0, t0, cfg=replace(OFF, w_field=900.0))
    ang, cm = _errors(fit, rot, transl)
    assert ang < 1.5 and cm < 0.6, (ang, cm)
    assert fit.info["terms"]["field"] < T * 0.9 * 0.01   # under 1 cm a frame (most of it the points' spacing)


def test_the_silhouette_term_fits_the_mask_and_leaves_person_pixels_alone(track):
    template, rot, transl, masks = track
    # A person in front hides a vertical strip through the middle of the box.
    person = np.zeros_like(masks)
    person[:, :, 150:175] = True
    ev = _evidence(template, rot, transl, masks, person)
    cfg = replace(OFF, w_silhouette=1.0)
    value = lambda ev, r, t, n=1: fit_object(template, ev, r, t, cfg=replace(cfg, iterations=n))  # noqa: E731
    # At the true pose, the hidden strip costs nothing; told nothing of the person, it would.
    hidden = _evidence(template, rot, transl, masks & ~person, None)
    at_truth = value(ev, rot, transl).info["terms"]["silhouette"]
    assert at_truth < 0.5 * value(hidden, rot, transl).info["terms"]["silhouette"]
    r0, t0 = _start(rot, transl, angle=0.05, shift=0.03)
    start, fit = value(ev, r0, t0), value(ev, r0, t0, 150)
    lateral = lambda f: 100 * np.linalg.norm((f.translation - transl)[:, :2], axis=1).max()  # noqa: E731
    assert fit.info["terms"]["silhouette"] < 0.8 * start.info["terms"]["silhouette"]
    assert fit.info["terms"]["silhouette"] < 1.05 * at_truth
    assert lateral(fit) < 0.5 * lateral(start) and lateral(fit) < 1.5, (lateral(start), lateral(fit))


def test_the_silhouette_costs_least_at_the_boxs_own_depth():
    # Its size in the mask is what tells a box's depth along its ray: at 640×480 a term whose
    # edge lay inside the mask's (the last allowed pixel's centre) cost least 4 % too far.
    k = CameraIntrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)
    template = load_template("boxmedium")
    rot = Rotation.from_rotvec([[0.1, 0.6 + 0.3 * i, 0.05] for i in range(4)]).as_matrix()
    transl = np.array([[0.3, 0.4, 3.2]] * 4)
    z3, z, zi = np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    evidence = [FrameEvidence(1.0, z3, z, zi, z3, z, zi, MaskEvidence.of(template.silhouette(r, t, k), None), k)
                for r, t in zip(rot, transl)]
    at = replace(OFF, w_silhouette=1.0, optimiser="adam", lr=0.0, iterations=1)   # the cost where it starts
    factors = np.array([0.96, 0.98, 0.99, 1.0, 1.01, 1.02, 1.04])
    cost = [fit_object(template, evidence, rot, transl * f, cfg=at).info["silhouette_per_frame"].mean() for f in factors]
    assert 0.99 <= factors[np.argmin(cost)] <= 1.01, dict(zip(factors, np.round(cost, 3)))


def test_the_acceleration_term_smooths_a_shaking_track(track):
    template, rot, transl, _ = track
    r0, t0 = _start(rot, transl, angle=0.0, shift=0.02, seed=1)
    cfg = replace(OFF, w_accel=1e4, w_field=50.0)
    shaking = fit_object(template, _evidence(template, rot, transl), rot, t0, cfg=replace(cfg, w_accel=0.0))
    smooth = fit_object(template, _evidence(template, rot, transl), rot, t0, cfg=cfg)
    acc = lambda x: np.abs(np.diff(x, 2, axis=0)).sum()  # noqa: E731
    assert acc(smooth.translation) < 0.5 * acc(t0)
    assert smooth.info["terms"]["acceleration"] < 0.3 * shaking.info["terms"]["acceleration"] + 1e-9


def test_the_rotation_term_keeps_hvop_nets_rotation_up_to_the_symmetry(track):
    template, rot, transl, _ = track
    r0, t0 = _start(rot, transl, angle=0.2)
    # HVOP-Net's rotation named as another member of the box's class (a half turn about x).
    hvop = rot @ np.diag([1.0, -1, -1])
    fit = fit_object(template, _evidence(template, rot, transl), r0, transl, hvop_rotation=hvop,
                     cfg=replace(OFF, w_rotation=20.0))
    assert template.symmetry.error_deg(rot, fit.rotation).max() < 0.5
    assert np.degrees(Rotation.from_matrix(np.swapaxes(fit.rotation, 1, 2) @ rot).magnitude()).max() < 0.5


def test_the_contact_term_pulls_the_paired_points_together(track):
    template, rot, transl, _ = track
    ev = _with_hand(template, _evidence(template, rot, transl), rot, transl)
    moved = transl + np.array([0.0, 0.0, 0.02])   # 2 cm off: the contacts are still found near
    cfg = replace(OFF, w_contact=1e3)
    start = fit_object(template, ev, rot, moved, cfg=replace(cfg, iterations=1))
    fit = fit_object(template, ev, rot, moved, cfg=cfg)
    assert fit.info["contact_frames"] == T
    # Mean squared distances both ways: from about (2 cm)² to under (3 mm)².
    assert start.info["terms"]["contact"] > T * 1e-4 and fit.info["terms"]["contact"] < T * 1e-5


def test_the_touch_term_sets_the_object_at_the_contact_vertices_predicted_distance(track):
    """A hand on the box whose object points SIF-Net does not put in contact (as in a lift): the
    contact term has no pairs, the touch term alone brings the box 3 cm back onto the hand."""
    template, rot, transl, _ = track
    ev = _hand_alone(template, rot, transl)
    moved = transl + np.array([0.0, 0.01, 0.03])
    cfg = replace(OFF, w_contact=1e3, w_touch=1e3)
    start = fit_object(template, ev, rot, moved, cfg=replace(cfg, iterations=1))
    fit = fit_object(template, ev, rot, moved, cfg=cfg)
    assert fit.info["contact_frames"] == 0 and fit.info["terms"]["contact"] is None
    # The mean squared gap to the predicted distance: from about (2 cm)² to under (2 mm)².
    assert start.info["terms"]["touch"] > T * 1e-4 and fit.info["terms"]["touch"] < T * 4e-6
    assert np.linalg.norm(fit.translation - transl, axis=1).max() < 0.004


def test_the_touch_term_leaves_alone_an_object_the_hands_predicted_in_contact_are_far_from(track):
    """A person walking up to a box, 1 m off, whose forearms SIF-Net puts in contact: no frame is
    held (their gap is above ``touch_gate``), and the box stays where the field puts it; ungated,
    the term drags it towards the forearms."""
    template, rot, transl, _ = track
    ev = _hand_alone(template, rot, transl, body_offset=(1.0, 0.0, 0.0))
    cfg = replace(OFF, w_field=900.0, w_touch=1e3)
    gated, ungated = fit_object(template, ev, rot, transl, cfg=cfg), \
        fit_object(template, ev, rot, transl, cfg=replace(cfg, touch_gate=10.0))
    assert gated.info["held_frames"] == 0 and gated.info["terms"]["touch"] is None
    assert ungated.info["held_frames"] == T
    moved = lambda f: 100 * np.linalg.norm(f.translation - transl, axis=1).max()  # noqa: E731
    assert moved(gated) < 0.6 and moved(ungated) > 5.0, (moved(gated), moved(ungated))


def test_the_floor_term_sets_a_resting_object_on_the_floor_and_lets_none_sink_into_it(track):
    """The box on a floor 1.4 m below a camera looking 15° down. Started 8 cm above it, the
    floor term alone brings its lowest point back onto the floor; held 50 cm up it leaves it
    there; SIF-Net's points 10 cm under the floor do not pull it in."""
    template, rot, _, _ = track
    floor, resting = FLOOR, _resting(template, rot)
    cfg = replace(OFF, w_floor=1e5)
    fit = fit_object(template, _evidence(template, rot, resting), rot, resting + 0.08 * floor.normal, cfg=cfg,
                     floor=floor)
    assert fit.info["rest_frames"] == T
    assert np.abs(_lowest(template, fit.rotation, fit.translation)).max() < 0.005
    assert np.linalg.norm(fit.translation - resting, axis=1).max() < 0.01
    held = resting + 0.5 * floor.normal
    fit = fit_object(template, _evidence(template, rot, held), rot, held, cfg=cfg, floor=floor)
    assert fit.info["rest_frames"] == 0 and np.abs(fit.translation - held).max() < 1e-4
    # The field alone sinks it 10 cm into the floor; with the floor's support it stays on it.
    sunk = resting - 0.1 * floor.normal
    ev = _evidence(template, rot, sunk)
    for w, below in ((0.0, -0.09), (1e5, -0.01)):
        fit = fit_object(template, ev, rot, resting + 0.02 * floor.normal, cfg=replace(cfg, w_field=900.0, w_floor=w),
                         floor=floor)
        h = _lowest(template, fit.rotation, fit.translation)
        assert (h < below).all() if w == 0 else (h > below).all(), (w, h)


def test_the_contacts_count_a_tenth_where_the_object_rests_on_the_floor(track):
    """A box with a hand 2 cm off it: resting on the floor, its contact term is
    ``contact_resting`` of what it is held up or with no floor known (the floor holds it there)."""
    template, rot, _, _ = track
    floor, resting = FLOOR, _resting(template, rot)
    cfg = replace(OFF, w_contact=1e3, w_floor=1e4, iterations=1)   # the start's terms
    values = {}
    for name, transl in (("resting", resting), ("held", resting + 0.5 * floor.normal)):
        ev = _with_hand(template, _evidence(template, rot, transl), rot, transl, body_offset=(0.0, 0.0, 0.02))
        for known in (True, False):
            fit = fit_object(template, ev, rot, transl, cfg=cfg, floor=floor if known else None)
            values[name, known] = fit.info["terms"]["contact"]
            assert fit.info["rest_frames"] == (T if (known and name == "resting") else 0)
    assert values["resting", False] > T * 1e-4
    np.testing.assert_allclose(values["resting", True], cfg.contact_resting * values["resting", False], rtol=1e-5)
    np.testing.assert_allclose(values["held", True], values["held", False], rtol=1e-6)


def test_the_upright_term_stands_a_resting_object_as_its_template_stands_and_leaves_a_held_one(track):
    """Templates stand with y up; a box resting on the floor tilted 20° about its x axis is
    turned back upright, about that axis alone; held 50 cm up, its tilt is left."""
    template, _, _, _ = track
    floor = FLOOR
    up = np.array([0.0, 1.0, 0.0])   # the template's y axis
    # Upright in the camera: the template's y along the floor's normal, headings apart.
    level = Rotation.align_vectors([floor.normal], [[0.0, 1.0, 0.0]])[0].as_matrix()
    upright = np.stack([level @ Rotation.from_rotvec([0.0, a, 0.0]).as_matrix() for a in np.linspace(0, 1, T)])
    tilted = upright @ Rotation.from_rotvec([np.radians(20.0), 0.0, 0.0]).as_matrix()
    resting = _resting(template, tilted)
    cfg = replace(OFF, w_floor=1e4, w_upright=1e3)
    for lift, rests in ((0.0, True), (0.5, False)):
        at = resting + lift * floor.normal
        fit = fit_object(template, _evidence(template, tilted, at), tilted, at, cfg=cfg, floor=floor)
        tilt = np.degrees(np.arccos(np.clip(np.abs(fit.rotation @ up @ floor.normal), 0, 1)))
        if rests:
            assert fit.info["rest_frames"] == T and tilt.max() < 1.0, tilt
            heading = np.degrees(Rotation.from_matrix(np.swapaxes(fit.rotation, 1, 2) @ upright).magnitude())
            assert heading.max() < 1.0, heading
        else:
            assert fit.info["rest_frames"] == 0 and np.allclose(tilt, 20.0, atol=0.01), tilt


def test_the_floor_is_the_one_under_the_bodies_feet_in_batch_and_on_a_stream(track):
    """The floor the object stage rests objects on is found under the SMPL-T bodies' foot
    vertices: over all frames in batch, from the 10th body on in a stream."""
    from vistracker_ros.body import PART_NAMES
    from vistracker_ros.joint_optimisation.run import ObjectStageStream, evidence_floor

    template, rot, transl, _ = track
    normal, rng = floor_normal(15.0), np.random.default_rng(4)
    parts = np.r_[np.full(40, PART_NAMES.index("left_foot")), np.full(40, PART_NAMES.index("torso"))]
    frames = []
    for i in range(12):   # feet on the floor 1.4 m below the camera, walking across it; the rest 0.5 m up
        across = np.c_[rng.uniform(-0.3, 0.3, 80) + 0.1 * i, np.zeros(80), rng.uniform(2.4, 2.8, 80)]
        on_floor = across + (-1.4 - across @ normal)[:, None] * normal
        body = (on_floor + np.where(parts[:, None] == parts[0], 0.0, 0.5) * normal).astype(np.float32)
        frames.append(replace(_evidence(template, rot, transl)[i % T], body_vertices=body, body_parts=parts,
                              body_udf_o=np.ones(80, np.float32)))
    plane = evidence_floor(frames, 15.0)
    assert np.allclose(plane.normal, normal) and abs(plane.offset + 1.4) < 1e-3
    assert evidence_floor([replace(f, body_vertices=np.zeros((0, 3), np.float32)) for f in frames]) is None
    stream = ObjectStageStream(template, replace(OFF, w_floor=1e4), window=8, stride=4, iterations=2, pitch_deg=15.0)
    for n, e in enumerate(frames, 1):
        stream.push(e, rot[0], transl[0])
        assert (stream.floor.plane is not None) == (n >= 10)
    assert abs(stream.floor.plane.offset + 1.4) < 1e-3


def test_the_smplt_worlds_scale_is_recovered_from_the_templates_size(track):
    """SIF-Net's points 15 % too far and too large (the body it was conditioned on was): with
    the silhouette, k comes out as 1/1.15 and the object at its true place."""
    template, rot, transl, masks = track
    ev = _evidence(template, rot, transl, masks, scale=1.15)
    r0, t0 = _start(rot, transl * 1.15, angle=0.1, shift=0.02)
    cfg = replace(OFF, w_field=900.0, w_silhouette=1.0, iterations=100)
    fixed = fit_object(template, ev, r0, t0, cfg=cfg)
    free = fit_object(template, ev, r0, t0, cfg=replace(cfg, fit_scale=True))
    assert abs(free.scale - 1 / 1.15) < 0.01 and fixed.scale == 1.0
    assert _errors(free, rot, transl)[1] < 2.0 < _errors(fixed, rot, transl)[1]


def test_the_stream_publishes_every_frame_once_in_order_and_as_well_as_the_batch(track):
    from vistracker_ros.joint_optimisation.run import ObjectStageStream

    template, rot, transl, masks = track
    n = 3 * T   # the track played three times over, forwards and back: 18 frames, one motion
    order = np.r_[np.arange(T), np.arange(T)[::-1], np.arange(T)]
    ev = _evidence(template, rot, transl, masks)
    ev = [ev[i] for i in order]
    r0, t0 = _start(rot[order], transl[order], angle=0.08, shift=0.02)
    stream = ObjectStageStream(template, replace(OFF, w_field=900.0, w_silhouette=1.0, w_accel=1e3), window=8,
                               stride=4, iterations=60)
    published = []
    for e, r, t in zip(ev, r0, t0):
        out = stream.push(e, r, t)
        published += out
    assert len(published) == (n // 4) * 4 - (8 - 4)   # the last window − stride frames wait, and the 2 of no update
    published += stream.flush()
    assert [i for i, *_ in published] == list(range(n))
    _, rot_online, transl_online, _ = zip(*published)
    err = 100 * np.linalg.norm(np.stack(transl_online) - transl[order], axis=1)
    start = 100 * np.linalg.norm(t0 - transl[order], axis=1)
    assert err.max() < 1.5 and err.mean() < 0.5 * start.mean(), (err, start)


def test_a_body_scaled_about_the_camera_is_taller_and_farther_by_the_same_ratio(anny_fitting):
    import torch as th

    from vistracker_ros.body import BodyParams
    from vistracker_ros.body import scale_body

    rest = anny_fitting.rest_params(2)
    body = rest.numpy()
    body["transl"] = np.array([[0.1, 0.2, 3.0], [0.2, 0.2, 3.1]], np.float32)
    scaled = scale_body(anny_fitting, body, 0.85)
    np.testing.assert_allclose(scaled["transl"], body["transl"] * 0.85, rtol=1e-6)
    with th.no_grad():
        height = lambda b: float(np.ptp(anny_fitting(BodyParams.from_numpy(b)).vertices[0, :, 1].numpy()))  # noqa: E731
    assert abs(height(scaled) / height(body) - 0.85) < 0.01


def test_the_joint_stream_keeps_every_frame_in_order_with_its_body(track):
    """Frames before the object was first seen go out at once with their body; the rest come
    from the object stage's windows, one output per frame, in stamp order; without a template
    HVOP-Net's poses pass through."""
    from vistracker_ros.joint_optimisation.run import JointInput, JointStream, ObjectStageStream, start_translation

    template, rot, transl, masks = track
    ev = _evidence(template, rot, transl, masks)
    r0, t0 = _start(rot, transl, angle=0.08, shift=0.02)
    cfg = replace(OFF, w_field=900.0, w_silhouette=1.0, w_accel=1e3)
    stamps = [1000 + 10 * i for i in range(T + 2)]
    bodies = [{"transl": np.array([0.0, 0.0, float(i)])} for i in range(T + 2)]
    inputs = [JointInput(bodies[i], ev[0], None, None) for i in range(2)]   # no object yet
    inputs += [JointInput(bodies[i + 2], ev[i], r0[i], t0[i]) for i in range(T)]
    stream = JointStream(template, cfg, window=4, stride=2, iterations=30)
    out = []
    for s, x in zip(stamps, inputs):
        out += stream.push(s, x)
    assert [s for s, _ in out[:2]] == stamps[:2] and all(o.rotation is None for _, o in out[:2])
    assert stream.pending == T - len(out) + 2
    out += stream.flush()
    assert [s for s, _ in out] == stamps and stream.pending == 0
    assert all(o.body is b for (_, o), b in zip(out, bodies))
    # The object stage's own result from the same starts, frame for frame.
    objects = ObjectStageStream(template, cfg, window=4, stride=2, iterations=30)
    alone = [p for e, r, t in zip(ev, r0, t0) for p in objects.push(e, r, start_translation(template, r, t, e))]
    alone += objects.flush()
    for (_, o), (_, r, t, _) in zip(out[2:], alone):
        np.testing.assert_allclose(o.translation, t, atol=1e-6)
        np.testing.assert_allclose(o.rotation, r, atol=1e-6)
    assert np.abs(np.stack([o.translation for _, o in out[2:]]) - t0).max() > 1e-3   # it did move them

    through = JointStream(None)
    passed = [p for s, x in zip(stamps, inputs) for p in through.push(s, x)]
    assert [s for s, _ in passed] == stamps and through.pending == 0
    np.testing.assert_array_equal(passed[-1][1].rotation, r0[-1])


def test_sif_nets_evidence_does_not_pull_an_object_lying_outside_its_box(track):
    """A box on the floor beyond the person, SIF-Net's points on it said to touch the body
    (its field is trained and searched within ±1 m of the body: of an object farther off it
    says nothing). Started at the mask's depth, the fit stays there when the body is 2 m
    nearer the camera; 0.5 m nearer, within the box, the contacts pull the box to the body. A
    body fitted 30 % too far (monocular scale) still has the box in reach."""
    template, rot, transl, masks = track
    blob = np.random.default_rng(5).normal(0, 0.2, (300, 3)).astype(np.float32)
    cfg = replace(OFF, w_field=900.0, w_silhouette=1.0, w_contact=1e3, iterations=100)
    errors = {}
    for name, gap in (("far", 2.0), ("near", 0.5)):
        ev = _evidence(template, rot, transl, masks)
        for i, e in enumerate(ev):
            body = transl[i] - [0.0, 0.0, gap]
            e.object_udf_h = np.full(len(e.object_points), 0.01, np.float32)
            e.object_parts = np.full(len(e.object_points), 5)
            e.body_vertices = np.concatenate([blob + body, e.object_points[:30] - [0.0, 0.0, gap]]).astype(np.float32)
            e.body_parts, e.body_udf_o = np.full(330, 5), np.full(330, 0.01, np.float32)
        assert in_reach(ev, transl).tolist() == [name == "near"] * T
        fit = fit_object(template, ev, rot, transl, cfg=cfg)
        errors[name] = 100 * np.linalg.norm(fit.translation - transl, axis=1).max()
    assert errors["far"] < 8.0 and errors["near"] > 20.0, errors
    # Held at its true depth by a body fitted 30 % too far and too tall (monocular scale): in reach.
    held = [replace(e, body_vertices=(blob + 1.3 * t).astype(np.float32)) for e, t in zip(ev, transl)]
    assert in_reach(held, transl).all()


def test_a_start_the_mask_contradicts_moves_to_the_masks_depth(track):
    """The mask's area and the template's size put the object on its ray at the right depth. A
    partly hidden object's start within the depth gap is kept, one a metre off is moved there
    unless the frame before's start lies nearer SIF-Net's; a fully visible object's start is the
    mask's whatever SIF-Net's."""
    from vistracker_ros.joint_optimisation.run import START_MASK_VISIBILITY, mask_translation, start_translation

    template, rot, transl, masks = track
    seen = _evidence(template, rot, transl, masks, vis=1.0)
    assert 0.5 < START_MASK_VISIBILITY   # the half-hidden case below is under it
    for i in range(T):
        t = mask_translation(template, rot[i], seen[i])
        assert abs(t[2] / transl[i, 2] - 1) < 0.05 and np.linalg.norm(t - transl[i]) < 0.15, (t, transl[i])
        near = transl[i] + [0.05, 0.0, 0.2]
        np.testing.assert_allclose(start_translation(template, rot[i], near, seen[i]), t)
        # Half of it hidden (the mask's area counted back over the visibility): SIF-Net's stands.
        half = replace(seen[i], visibility=0.5, mask=replace(seen[i].mask, area=0.5 * seen[i].mask.area))
        np.testing.assert_allclose(mask_translation(template, rot[i], half), t, rtol=1e-6)
        np.testing.assert_array_equal(start_translation(template, rot[i], near, half), near)
        np.testing.assert_allclose(start_translation(template, rot[i], transl[i] * 1.4, half), t, rtol=1e-6)
        # Given the frame before's start, the one of the two nearer it: an object moves little.
        far = transl[i] * 1.4
        np.testing.assert_array_equal(start_translation(template, rot[i], far, half, previous=far + 0.02), far)
        np.testing.assert_allclose(start_translation(template, rot[i], far, half, previous=t + 0.02), t, rtol=1e-6)
        np.testing.assert_allclose(start_translation(template, rot[i], far, seen[i], previous=far), t, rtol=1e-6)
    hidden = replace(seen[0], visibility=0.1)   # too little of it seen to measure
    assert mask_translation(template, rot[0], hidden) is None
    np.testing.assert_array_equal(start_translation(template, rot[0], transl[0] * 1.4, hidden), transl[0] * 1.4)


def test_phosa_like_fits_each_mask_from_random_starts_and_scales_the_human_to_the_hand_over_it(track):
    from vistracker_ros.body import PART_NAMES
    from vistracker_ros.geometry import silhouette
    from vistracker_ros.joint_optimisation.phosa_like import PhosaLikeConfig, fit_phosa_like

    template, rot, transl, masks = track
    frames = [(m, None) for m in masks[:4]]
    frames[2] = (None, None)                      # no mask: the nearest fitted frame's pose
    parts = np.full(50, PART_NAMES.index("torso"))
    parts[:25] = PART_NAMES.index("left_forearm")
    # A body off to the side; in frame 3 its hand lies on the ray of the box's centre, 1.25×
    # as far: the human is 1.25× too large and too far.
    body = np.tile(transl[:4, None] + [0.9, 0.0, 0.0], (1, 50, 1))
    body[3, :25] = 1.25 * transl[3] + np.random.default_rng(0).normal(0, 0.02, (25, 3))
    r, t, scale, fitted = fit_phosa_like(template, frames, K, body, parts, PhosaLikeConfig(starts=6))
    assert fitted.tolist() == [True, True, False, True]
    assert np.array_equal(t[2], t[1]) or np.array_equal(t[2], t[3])
    for i in (0, 1):
        drawn = silhouette(template.posed(r[i], t[i]), template.faces, K)
        assert (drawn & masks[i]).sum() / (drawn | masks[i]).sum() > 0.8
        assert np.linalg.norm(t[i] - transl[i]) < 0.25           # depth from the area: a box seen obliquely
    assert scale[:3].tolist() == [1.0, 1.0, 1.0]                  # no hand over the box
    # Scaled, the hand meets the fitted box's surface (its far face: reached first from behind).
    from scipy.spatial import cKDTree
    surface = cKDTree(template_samples(template, 2000) @ r[3].T + t[3])
    assert 0.7 < scale[3] < 0.95 and surface.query(scale[3] * body[3, :25])[0].mean() < 0.05, scale[3]
    assert surface.query(body[3, :25])[0].mean() > 0.3


def test_the_masks_translation_centres_the_templates_silhouette_on_the_mask():
    """A toolbox's vertex mean (its origin) lies off its silhouette's centre (the handle's
    vertices pull it up): the mask's translation still puts the template where it was drawn,
    not its origin on the ray through the mask's centre."""
    from vistracker_ros.joint_optimisation.run import mask_translation

    template = load_template("toolbox")
    for rotvec, transl in (([0.0, 0.6, 0.0], [0.3, 0.5, 3.0]), ([0.4, -1.2, 0.1], [-0.5, 0.2, 2.4])):
        rot = Rotation.from_rotvec(rotvec).as_matrix()
        mask = template.silhouette(rot, np.asarray(transl), K)
        evidence = replace(_evidence(template, rot[None].repeat(T, 0), np.tile(transl, (T, 1)), vis=1.0)[0],
                           mask=MaskEvidence.of(mask, None))
        ray = np.array([(evidence.mask.centre[0] - K.cx) / K.fx, (evidence.mask.centre[1] - K.cy) / K.fy, 1.0])
        on_ray = ray * transl[2] - transl   # the origin on the mask centre's ray, at the true depth
        assert np.linalg.norm(on_ray[:2]) > 0.03   # the premise: that would be centimetres off
        t = mask_translation(template, rot, evidence)
        # Across the ray the orthographic centroid is off the perspective one by a centimetre here;
        # the depth was 1.6–1.9 % too near with OpenCV's fill, whose silhouettes were too large.
        assert np.linalg.norm((t - transl)[:2]) < 0.02 and abs(t[2] / transl[2] - 1) < 0.0125, (t, transl)


def test_the_templates_silhouette_area_matches_a_ten_times_finer_raster():
    """A chair (thin legs, slats) and a keyboard (thin) at random rotations: the area the mask's
    depth comes from is within 1 % of a raster ten times finer. OpenCV's fill, which takes
    every cell an edge touches, made the chair's 9 % and the keyboard's 15 % too large at 5 mm."""
    from vistracker_ros.joint_optimisation.run import _silhouette_along_z

    for name in ("chairwood", "keyboard"):
        template = load_template(name)
        for rotvec in ([0.3, 2.0, -0.4], [1.4, 0.2, 0.7]):
            rot = Rotation.from_rotvec(rotvec).as_matrix()
            area, centroid = _silhouette_along_z(template, rot)
            fine_area, fine_centroid = _silhouette_along_z(template, rot, cells=2000)
            assert abs(area / fine_area - 1) < 0.01, (name, area, fine_area)
            assert np.linalg.norm(centroid - fine_centroid) < 0.003


def test_the_heading_of_an_object_no_one_holds_is_searched_by_its_silhouette():
    """A suitcase standing on the floor 3 m away, HVOP-Net's rotation 90° off its heading and
    tilted: the start found stands it upright at its heading (within 10°: a silhouette seen from
    3 m tells a few degrees of heading from a few centimetres of depth) and on its place (within
    7 cm), and keeps that heading in the next frame. A hand on it (SIF-Net's contacts, in reach)
    or a ball (no heading) leaves the start alone."""
    from vistracker_ros.joint_optimisation.run import HeadingSearch

    k = CameraIntrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)
    template = load_template("suitcase")
    level = Rotation.align_vectors([FLOOR.normal], [[0.0, 1.0, 0.0]])[0].as_matrix()
    truth = Rotation.from_rotvec(FLOOR.normal * np.radians(40.0)).as_matrix() @ level
    transl = np.array([0.4, 0.0, 3.0])
    transl = transl - _lowest(template, truth[None], transl[None])[0] * FLOOR.normal   # on the floor
    mask = MaskEvidence.of(template.silhouette(truth, transl, k), None)
    hvop = Rotation.from_rotvec(FLOOR.normal * np.radians(90.0)).as_matrix() @ truth @ \
        Rotation.from_rotvec([0.15, 0.0, 0.0]).as_matrix()
    body = np.random.default_rng(0).normal([-1.5, 0.2, 3.0], 0.2, (50, 3)).astype(np.float32)
    z3, z, zi = np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    free = FrameEvidence(1.0, z3, z, zi, body, np.full(50, 1.0, np.float32), np.zeros(50, np.int64), mask, k)
    search = HeadingSearch(template)
    start = transl + [0.0, 0.0, 0.4]
    for _ in range(2):   # the second frame from the heading kept
        r, t, searched = search.start(free, hvop, start, FLOOR)
        assert searched
        assert template.symmetry.error_deg(truth[None], r[None])[0] < 10.0
        assert np.linalg.norm(t - transl) < 0.07, t - transl
    assert search.kept is not None
    near = transl + np.array([0.3, 0.0, 0.0], np.float32)
    held = replace(free, body_vertices=np.tile(near, (50, 1)).astype(np.float32),
                   body_udf_o=np.full(50, 0.01, np.float32))
    r, t, searched = search.start(held, hvop, start, FLOOR)
    assert not searched and np.array_equal(r, hvop) and np.array_equal(t, start)
    ball = HeadingSearch(load_template("basketball"))
    assert not ball.start(free, hvop, start, FLOOR)[2]


def test_frames_before_sif_net_first_gives_a_pose_get_no_object_pose_and_the_rest_are_fitted(track):
    """A sequence whose first two frames have no SIF-Net pose (the object not seen yet): the
    batch path leaves them without an object pose, as the graph does, and fits the others."""
    from vistracker_ros.joint_optimisation.run import empty_evidence, fit_object_online, joint_results, object_init
    from vistracker_ros.results import FrameResult, Results

    template, rot, transl, masks = track
    lead = 2
    body = {"global_orient": np.zeros(3), "body_pose": np.zeros((2, 3)), "transl": np.array([0.0, 0.0, 2.5]),
            "shape": np.zeros(4)}
    r0, t0 = _start(rot, transl, angle=0.08, shift=0.02)
    frames = [FrameResult(f"f{i:02d}", 1000 + i, valid=i >= lead, body=body) for i in range(lead)]
    frames += [FrameResult(f"f{i + lead:02d}", 1000 + i + lead, body=body, object_rotation=r0[i],
                           object_translation=t0[i], object_visibility=0.9) for i in range(T)]
    raw = Results("anny", "boxmedium", frames=frames)
    evidence = [empty_evidence(K)] * lead + _evidence(template, rot, transl, masks)
    init = object_init(raw, raw, None)
    assert init.first == lead and len(init.tracked().rotation) == T
    seen = []   # HVOP-Net's infill sees the frames from the first pose on, as in the graph
    with_infill = object_init(raw, raw, lambda track: seen.append(track) or track.object_rot[::-1])
    assert len(seen) == 1 and len(seen[0]) == T and seen[0].visibility.min() == 0.9
    assert np.array_equal(with_infill.rotation[lead:], r0[::-1])
    cfg = replace(OFF, w_field=900.0, w_silhouette=1.0, w_accel=1e3)
    r, t, k = fit_object_online(template, evidence[init.first:], init.tracked(), cfg, window=4, stride=2, iterations=30)
    out = joint_results(raw, raw, r, t, k, None, init.first)
    assert [f.name for f in out.frames] == [f.name for f in frames]
    assert all(f.object_rotation is None and f.object_translation is None for f in out.frames[:lead])
    fitted = np.stack([f.object_translation for f in out.frames[lead:]])
    err, start = (100 * np.linalg.norm(x - transl, axis=1).mean() for x in (fitted, t0))
    assert err < 0.5 * start, (err, start)
    none = joint_results(raw, raw, None, None, None, None)
    assert all(f.object_rotation is None for f in none.frames) and none.frames[0].valid is False
