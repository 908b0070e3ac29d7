"""`vistracker bench detector`: the built-in detector against the data engine's keypoints and
masks on a generated split, and against OpenPose and a given mask on a real photograph.

Per sequence it writes a copy in the BEHAVE layout (the images linked, the rest the
detector's: ``k1.color.json`` with the BODY_25 keypoints and, under ``mediapipe33``, MediaPipe's
own landmarks, ``k1.person_mask.png``, ``k1.obj_rend_mask.png``), so the prefit's benchmark
can run on it beside the engine's: SMPL CD with the detector's keypoints, in either layout.
The object's mask tracking starts from the box of the true object mask in the first frame that shows it.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

from vistracker_ros.detection.person import TRACKING_CONFIDENCE
from vistracker_ros.evaluation import mask_height, mask_iou

__all__ = ["detect_sequence", "real_photo_figures", "run_detector_benchmark", "format_detector_table"]


def _keypoint_error(found: np.ndarray, given: np.ndarray, height: float, min_conf: float = 0.3) -> float:
    """Median distance (fraction of the person's height) over keypoints both give with confidence."""
    both = (found[:, 2] > min_conf) & (given[:, 2] > min_conf)
    if not both.any() or not height > 0:
        return float("nan")
    return float(np.median(np.linalg.norm(found[both, :2] - given[both, :2], axis=1)) / height)


def detect_sequence(seq_dir: Path, out_dir: Path, frames: int | None = None, progress=print,
                    tracking_confidence: float = TRACKING_CONFIDENCE, facing: bool = True,
                    segmenter: bool = True) -> dict:
    """The detector and mask tracker over one sequence; writes the detected copy to ``out_dir``
    and returns its figures (resumes: a finished copy's figures are read back).
    ``tracking_confidence``: MediaPipe's ``min_tracking_confidence``;
    ``facing``: with the facing check (detection.facing), ``segmenter``: the object's masks by the
    learned segmenter (detection.segmenter; False: GrabCut), as the detector node runs by default."""
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.detection import DetectionInput, DetectionStream, ObjectMaskTracker, PersonDetector
    from vistracker_ros.detection.facing import FacingCheck, load_facing
    from vistracker_ros.detection.segmenter import load_segmenter
    from vistracker_ros.detection.stream import LOST, NO_PERSON, UNMIRRORED

    done = out_dir / "detector.json"
    if done.exists():
        return json.loads(done.read_text())
    seq = BehaveSequence(seq_dir)
    n = len(seq) if frames is None else min(frames, len(seq))
    person = PersonDetector(video=True, min_tracking_confidence=tracking_confidence)
    tracker = ObjectMaskTracker(segmenter=load_segmenter() if segmenter else None)
    stream = DetectionStream(person, tracker, facing=FacingCheck(load_facing()) if facing else None)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in ("gt.json", "info.json"):
        if (seq_dir / name).exists() and not (out_dir / name).exists():
            os.symlink((seq_dir / name).resolve(), out_dir / name)
    rows = []

    def record(f, d) -> None:
        full = f.object_full_mask
        vis = float(f.object_mask.sum() / max(full.sum(), 1)) if full is not None else float("nan")
        rows.append({"person_found": NO_PERSON not in d.notes, "person_iou": mask_iou(d.person_mask, f.person_mask),
                     "object_iou": mask_iou(d.object_mask, f.object_mask), "visibility": vis,
                     "object_lost": LOST in d.notes, "unmirrored": UNMIRRORED in d.notes,
                     "keypoint_error": _keypoint_error(d.keypoints, f.keypoints, mask_height(f.person_mask)),
                     "person_ms": d.person_ms, "object_ms": d.object_ms})
        frame_dir = out_dir / f.name
        frame_dir.mkdir(exist_ok=True)
        colour = next(seq_dir.joinpath(f.name).glob("k1.color.*g"))
        if not (frame_dir / colour.name).exists():
            os.symlink(colour.resolve(), frame_dir / colour.name)
        (frame_dir / "k1.color.json").write_text(json.dumps({"body_joints": d.keypoints.reshape(-1).tolist(),
                                                             "mediapipe33": d.landmarks.reshape(-1).tolist()}))
        cv2.imwrite(str(frame_dir / "k1.person_mask.png"), d.person_mask.astype(np.uint8) * 255)
        cv2.imwrite(str(frame_dir / "k1.obj_rend_mask.png"), d.object_mask.astype(np.uint8) * 255)
        if full is not None:
            cv2.imwrite(str(frame_dir / "k1.obj_rend_full.png"), full.astype(np.uint8) * 255)

    # The frames are read first, so that the timing is the detector's alone: read on the way, the
    # next frame's MediaPipe would run during the reading for free.
    frames = [seq.frame(i) for i in range(n)]
    # The object's box where it is first in view (a sequence may open with it hidden).
    start = next((i for i, f in enumerate(frames) if f.object_mask.any()), None)
    box = None
    if start is not None:
        ys, xs = np.nonzero(frames[start].object_mask)
        box = (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
    detections = []
    t0 = time.perf_counter()
    for i, f in enumerate(frames):
        detections += stream.push(i, DetectionInput(f.image, object_box=box if i == start else None))
    detections += stream.flush()
    per_frame_ms = 1000 * (time.perf_counter() - t0) / n
    for i, d in detections:
        record(frames[i], d)
        if (i + 1) % 100 == 0:
            progress(f"  {seq_dir.name}: {i + 1}/{n} frames")
    stream.close()
    visible = [r["object_iou"] for r in rows if r["visibility"] >= 0.5]
    doc = {"frames": n, "person_found": float(np.mean([r["person_found"] for r in rows])),
           "person_iou_median": float(np.median([r["person_iou"] for r in rows])),
           "object_iou_median_visible": float(np.median(visible)) if visible else float("nan"),
           "object_lost_frames": int(sum(r["object_lost"] for r in rows)),
           "unmirrored_frames": int(sum(r["unmirrored"] for r in rows)),
           "keypoint_error_median": float(np.nanmedian([r["keypoint_error"] for r in rows])),
           "person_ms": float(np.median([r["person_ms"] for r in rows])),
           "object_ms": float(np.median([r["object_ms"] for r in rows])),
           # Per frame of the stream: MediaPipe on one frame overlaps the tracker on the one before.
           "detector_ms": per_frame_ms}
    done.write_text(json.dumps(doc, indent=1))
    return doc


def real_photo_figures(folder: Path, facing: bool = True) -> dict:
    """The detector on a photograph in the CHORE sample layout (``k1.color.jpg``, ``k1.color.json``
    with OpenPose's ``body_joints``, ``k1.person_mask.jpg``): keypoint error (fraction of the
    person's height) and mask IoU; with the facing check unless ``facing`` is False."""
    from vistracker_ros.detection import DetectionInput, DetectionStream, PersonDetector
    from vistracker_ros.detection.facing import FacingCheck, load_facing
    from vistracker_ros.detection.stream import NO_PERSON, UNMIRRORED

    rgb = cv2.imread(str(folder / "k1.color.jpg"))[..., ::-1].copy()
    given = cv2.imread(str(next(folder.glob("k1.person_mask.*"))), cv2.IMREAD_GRAYSCALE) > 127
    openpose = np.asarray(json.loads((folder / "k1.color.json").read_text())["body_joints"]).reshape(25, 3)
    detector = PersonDetector(video=False)
    stream = DetectionStream(detector, facing=FacingCheck(load_facing()) if facing else None)
    found = stream.detect(DetectionInput(rgb))
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        detector(rgb)
        times.append(1000 * (time.perf_counter() - t0))
    stream.close()
    if NO_PERSON in found.notes:
        return {"person_found": False}
    return {"person_found": True, "keypoint_error_median": _keypoint_error(found.keypoints, openpose, mask_height(given)),
            "person_iou": mask_iou(found.person_mask, given), "ms": float(np.median(times)),
            "unmirrored": UNMIRRORED in found.notes,
            "size": [int(rgb.shape[1]), int(rgb.shape[0])]}


def run_detector_benchmark(split: Path, out: Path, sequences: int | None = None, frames: int | None = None,
                           real: Path | None = None, prefit: bool = False, progress=print,
                           tracking_confidence: float = TRACKING_CONFIDENCE, facing: bool = True,
                           segmenter: bool = True) -> dict:
    seqs = sorted(p.parent for p in Path(split).glob("*/gt.json"))[:sequences]
    if not seqs:
        raise FileNotFoundError(f"{split}: no sequence folders with gt.json")
    report: dict = {"split": str(split), "sequences": [s.name for s in seqs], "per_sequence": {}}
    for k, s in enumerate(seqs, 1):
        doc = detect_sequence(s, out / "detected" / s.name, frames, progress, tracking_confidence, facing, segmenter)
        report["per_sequence"][s.name] = doc
        progress(f"[{k}/{len(seqs)}] {s.name}: person IoU {doc['person_iou_median']:.3f}, object IoU (vis ≥ 0.5) "
                 f"{doc['object_iou_median_visible']:.3f}, keypoints {100 * doc['keypoint_error_median']:.1f} % of "
                 f"height, {doc['detector_ms']:.1f} ms/frame")
    docs = list(report["per_sequence"].values())
    report["median"] = {k: float(np.nanmedian([d.get(k, np.nan) for d in docs])) for k in docs[0] if k != "frames"}
    report["unmirrored_frames"] = int(sum(d.get("unmirrored_frames", 0) for d in docs))
    if real is not None:
        from vistracker_ros.prefit.benchmark import real_photo_fit

        report["real"] = real_photo_figures(Path(real), facing)
        # The prefit on the photograph's OpenPose keypoints, without and with the person-mask term.
        report["real_prefit"] = [real_photo_fit(Path(real), out / f"real_prefit_{w:g}", w) for w in (0.0, 1.0)]
    if prefit:
        from vistracker_ros.prefit.benchmark import run_prefit_benchmark

        engine = run_prefit_benchmark(split, out / "prefit_engine", ["windowed"], sequences, frames, progress=progress)
        detected = run_prefit_benchmark(out / "detected", out / "prefit_detected", ["windowed"], sequences, frames,
                                        progress=progress)
        report["prefit"] = {"engine": engine["methods"]["windowed"]["mean"],
                            "detector": detected["methods"]["windowed"]["mean"]}
    return report


def format_detector_table(report: dict) -> str:
    m = report["median"]
    lines = [f"built-in detector on {len(report['sequences'])} sequences of {report['split']} (medians over sequences)",
             f"person found in {100 * m['person_found']:.1f} % of frames; person mask IoU {m['person_iou_median']:.3f}; "
             f"object mask IoU (visibility ≥ 0.5) {m['object_iou_median_visible']:.3f}",
             f"keypoints vs the engine's: {100 * m['keypoint_error_median']:.1f} % of the person's height; sides "
             f"swapped by the facing check in {report.get('unmirrored_frames', 0)} frames",
             f"time per frame: person {m['person_ms']:.1f} ms, object mask {m['object_ms']:.1f} ms, "
             f"together {m['detector_ms']:.1f} ms"]
    if "real" in report and report["real"].get("person_found"):
        r = report["real"]
        lines.append(f"real photograph ({r['size'][0]}x{r['size'][1]}): keypoints vs OpenPose "
                     f"{100 * r['keypoint_error_median']:.2f} % of height, person mask IoU {r['person_iou']:.3f}, "
                     f"{r['ms']:.1f} ms")
    for fit in report.get("real_prefit", []):
        lines.append(f"real photograph, batch prefit on OpenPose's keypoints, person-mask term at {fit['silhouette']:g}: "
                     f"body IoU {fit['body_iou']:.3f}, keypoints {100 * fit['keypoint_error_median']:.2f} % of height")
    if "prefit" in report:
        e, d = report["prefit"]["engine"], report["prefit"]["detector"]
        lines.append(f"prefit (windowed) SMPL CD w=1 / w=10: engine's keypoints {e['smpl_cd_w1']:.2f} / "
                     f"{e['smpl_cd_w10']:.2f} cm, detector's {d['smpl_cd_w1']:.2f} / {d['smpl_cd_w10']:.2f} cm "
                     f"(ratio at w=10 {d['smpl_cd_w10'] / e['smpl_cd_w10']:.2f})")
    for name, d in report["per_sequence"].items():
        lines.append(f"  {name:40s} person IoU {d['person_iou_median']:.3f}  object IoU {d['object_iou_median_visible']:.3f}"
                     f"  lost {d['object_lost_frames']:3d}  kp {100 * d['keypoint_error_median']:.1f} %"
                     f"  {d['detector_ms']:.1f} ms")
    return "\n".join(lines)
