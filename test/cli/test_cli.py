import copy
import json

import numpy as np
import pytest

from vistracker_ros.cli.main import build_parser, main
from vistracker_ros.config import config_dir, load_config
from vistracker_ros.results import load_results, save_results


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    out = capsys.readouterr().out
    for cmd in ("eval", "demo", "prepare"):
        assert cmd in out


def test_a_node_command_parses_without_importing_the_body_model_or_roma():
    """Each node's process is a `vistracker node` command: its parser alone is built, and what
    it imports leaves out roma (with torch._dynamo, 1.5 s at each start)."""
    import subprocess
    import sys

    code = ("import sys; from vistracker_ros.cli.main import build_parser; "
            "a = build_parser('node').parse_args(['node', 'ingest']); "
            "print(a.name, 'roma' in sys.modules, 'vistracker_ros.body.model' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["ingest", "False", "False"]


def test_eval_of_ground_truth_against_itself_prints_zeros(tmp_path, short_sequence, capsys):
    save_results(short_sequence, tmp_path / "seq")  # a folder holding results.json
    rc = main(["eval", "--pred", str(tmp_path / "seq"), "--gt", str(tmp_path / "seq" / "results.json"),
               "--samples", "2000", "--json", str(tmp_path / "m.json")])
    assert rc == 0
    m = json.loads((tmp_path / "m.json").read_text())
    for key in ("smpl_cd_w1", "obj_cd_w1", "smpl_cd_w10", "obj_cd_w10", "obj_rot_deg", "obj_transl_cm", "accel"):
        assert m[key] == pytest.approx(0.0, abs=1e-4)
    assert m["frames"] == 12
    assert "Align w=1" in capsys.readouterr().out


def test_eval_of_a_perturbed_copy_prints_the_expected_errors(tmp_path, short_sequence):
    pred = copy.deepcopy(short_sequence)
    for f in pred.frames:
        f.object_translation = f.object_translation + np.array([0.04, 0.0, 0.0])
    save_results(short_sequence, tmp_path / "gt.json")
    save_results(pred, tmp_path / "pred.json")
    assert main(["eval", "--pred", str(tmp_path / "pred.json"), "--gt", str(tmp_path / "gt.json"),
                 "--samples", "2000", "--json", str(tmp_path / "m.json")]) == 0
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["obj_transl_cm"] == pytest.approx(4.0, abs=1e-4)
    assert m["obj_rot_deg"] == pytest.approx(0.0, abs=1e-4)
    assert m["obj_cd_w1"] > 0.5


def test_eval_reports_bad_input_with_exit_code_2(tmp_path, capsys):
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["eval", "--pred", str(tmp_path / "bad.json"), "--gt", str(tmp_path / "bad.json")]) == 2
    assert "bad.json" in capsys.readouterr().err


def test_config_is_found_next_to_the_package():
    assert (config_dir() / "vistracker.yaml").is_file()
    assert load_config()["evaluation"]["window_seconds"] == 10.0


@pytest.mark.slow
def test_demo_writes_results_metrics_and_overlay(tmp_path):
    import cv2

    assert main(["demo", "--out", str(tmp_path), "--frames", "6"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["runtime"]["frames_in"] == metrics["runtime"]["frames_out"] == 6
    assert metrics["tracked"]["missing"] == 0
    # The tracked body lies within a hand's width of the truth (the prefit tests bound it tighter).
    assert 0.0 < metrics["tracked"]["smpl_cd_w1"] < 15.0
    assert metrics["corrupted"]["obj_rot_deg"] > 1.0 and metrics["corrupted"]["smpl_cd_w10"] > 0.1
    overlay = cv2.imread(str(tmp_path / "overlay.png"))
    assert overlay.shape == (480, 1280, 3)
    # The meshes cover part of each panel: pixels differ from the plain gradient background.
    assert (overlay[:, :640].std(axis=1) > 5).any()


@pytest.mark.slow
def test_bench_prefit_scores_each_method_and_resumes(generated, generated_split, tmp_path, capsys):
    folder, split = generated[0], generated_split
    args = ["bench", "prefit", "--data", str(split), "--out", str(tmp_path / "out"), "--methods", "smplt",
            "fixed-depth", "--workers", "1"]
    assert main(args) == 0
    table = capsys.readouterr().out
    report = json.loads((tmp_path / "out" / "prefit_bench.json").read_text())
    smplt, fixed = (report["methods"][m]["mean"] for m in ("smplt", "fixed-depth"))
    assert 0 < smplt["smpl_cd_w1"] < 10 and smplt["smpl_cd_w1"] < fixed["smpl_cd_w1"] + 1.0
    assert "SMPL-T benchmark on 1 sequences" in table and "[2/2] fixed-depth boxmedium" in table
    # A second run reads the finished sequences back instead of fitting them again.
    before = (tmp_path / "out" / "smplt" / folder.name / "metrics.json").stat().st_mtime_ns
    assert main(args) == 0
    assert (tmp_path / "out" / "smplt" / folder.name / "metrics.json").stat().st_mtime_ns == before
    assert json.loads((tmp_path / "out" / "prefit_bench.json").read_text())["methods"] == report["methods"]


@pytest.mark.slow
def test_bench_pipeline_writes_every_stage_scores_each_method_and_resumes(generated, generated_split, tmp_path,
                                                                         capsys):
    folder, split = generated[0], generated_split
    out = tmp_path / "out"
    methods = ["no_joint", "no_smplt", "full_batch", "graph", "chore_like", "phosa_like"]
    args = ["bench", "pipeline", "--data", str(split), "--out", str(out), "--methods", *methods, "--set", "iterations=20"]
    assert main(args) == 0
    assert "| full_batch |" in capsys.readouterr().out and (out / "report.md").exists()
    assert (out / "sifnet" / folder.name / "evidence.npz").exists()
    report = json.loads((out / "metrics.json").read_text())
    assert report["config"]["iterations"] == 20
    frames = len(load_results(folder / "gt.json").frames)
    assert (out / "chore_sifnet" / folder.name / "evidence.npz").exists()   # conditioned on the fixed-depth prefit
    assert (out / "prefit_per_frame" / folder.name / "results.json").exists()  # PHOSA-like's human
    assert report["methods"]["graph"]["fps"] > 0 and report["methods"]["graph"]["latency_p50_ms"] > 0
    assert (out / "occlusion.png").stat().st_size > 0
    occlusion = report["occlusion"]
    assert sum(occlusion["bin_frames"]) == frames and set(occlusion["methods"]) == set(methods)
    assert 0 < report["metric_noise"]["obj_cd_w1"] < 2.5 and 0 < report["metric_noise"]["smpl_cd_w10"] < 2.5
    for method in methods:
        m = report["per_sequence"][method][folder.name]
        assert m["frames"] == frames and 0 < m["obj_transl_cm"] < 100 and 0 < m["smpl_cd_w1"] < 15
        assert len(load_results(out / "pipeline" / method / folder.name / "results.json").frames) == frames
    # full_batch's bodies went through the body stage (Eq. 3), no_joint's are the prefit's.
    refined, prefit = (load_results(out / "pipeline" / m / folder.name / "results.json").stacked_body()["body_pose"]
                       for m in ("full_batch", "no_joint"))
    assert report["body_stage"]["w_human"] > 0 and 0 < np.abs(refined - prefit).max() < 0.5
    before = (out / "pipeline" / "full_batch" / folder.name / "metrics.json").stat().st_mtime_ns
    assert main(args) == 0
    assert (out / "pipeline" / "full_batch" / folder.name / "metrics.json").stat().st_mtime_ns == before
