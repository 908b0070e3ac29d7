"""`vistracker run` on a live topic: frames published by a camera-like node are tracked, and
SIGINT stops the graph cleanly with the frames still in the window flushed into --out."""
from __future__ import annotations

import pytest

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.nodes.stage import RELIABLE
from vistracker_ros.nodes.sources import SourceNode, sequence_frames
from vistracker_ros.results import load_results


@pytest.mark.slow
def test_live_topic_run_flushes_on_sigint(generated, tmp_path, ros_context, spin_until):
    folder, _ = generated
    seq = BehaveSequence(folder)
    camera = SourceNode(context=ros_context, namespace="/live")
    heard: list[JointState] = []
    camera.create_subscription(JointState, "/livegraph/body/joint_states", heard.append,
                               RELIABLE)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(camera)
    out = tmp_path / "live.json"
    # flush_after is long, so only the SIGINT path can bring out the last window; reliable input, so
    # no frame is lost to best-effort delivery on a loaded machine (this test is about stopping).
    proc = _Run(["--source", "topic:/live/camera/image_raw", "--namespace", "/livegraph", "--out", str(out),
                 "--set", "prefit.window=8", "--set", "prefit.stride=4", "--set", "prefit.iterations=5",
                 "--set", "prefit.flush_after=1000", "--set", "ingest.reliable_input=true"])
    try:
        proc.wait_listening()
        # The test's own subscription is outside the graph: matched too before the first frame.
        assert spin_until(executor, lambda: camera.subscriptions and all(
            s.get_publisher_count() > 0 for s in camera.subscriptions), timeout=30.0)
        for frame in sequence_frames(seq):
            camera.publish_frame(frame)
            spin_until(executor, lambda: False, timeout=0.05)
        assert spin_until(executor, lambda: len(heard) >= 8, timeout=30.0), len(heard)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=60)
        assert proc.returncode == 0, output
    finally:
        if proc.poll() is None:
            proc.kill()
        camera.destroy_node()
    results = load_results(out)
    assert [f.name for f in results.frames] == seq.frames
    assert all(f.valid and f.body["transl"][2] > 0.5 for f in results.frames)


class _Run:
    """`vistracker run` in a child process, its output read as it comes: a live graph loses the
    frames a camera sends before it says it listens (its links matched), so a test waits for that."""

    def __init__(self, args: list[str]) -> None:
        import threading

        self.proc = subprocess.Popen([sys.executable, "-m", "vistracker_ros.cli.main", "run", *args],
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self.reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True)
        self.reader.start()

    def wait_listening(self, timeout: float = 120.0) -> None:
        end = time.monotonic() + timeout
        while not any("listening on" in line for line in self.lines):
            assert self.proc.poll() is None and time.monotonic() < end, "".join(self.lines)
            time.sleep(0.1)

    def communicate(self, timeout: float) -> str:
        self.proc.wait(timeout=timeout)
        self.reader.join(timeout=10)
        return "".join(self.lines)

    def __getattr__(self, name):  # send_signal, poll, kill, returncode
        return getattr(self.proc, name)


def _publish(camera, executor, spin_until, frames, period: float) -> None:
    for frame in frames:
        camera.publish_frame(frame)
        spin_until(executor, lambda: False, timeout=period)


def _clean_up(proc: subprocess.Popen, camera) -> None:
    if proc.poll() is None:
        proc.kill()
    camera.destroy_node()


def _camera(ros_context, namespace: str):
    camera = SourceNode(context=ros_context, namespace=namespace)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(camera)
    return camera, executor


@pytest.mark.slow
def test_sigterm_midway_stops_promptly_and_counts_the_frames_that_came_after(generated, tmp_path, ros_context,
                                                                             spin_until):
    """Half the stream, SIGTERM, the other half: what came before is tracked, what came after is
    counted as dropped (arrived after stop), inputs and outputs are counted apart, nothing is lost."""
    import json

    seq = BehaveSequence(generated[0])
    camera, executor = _camera(ros_context, "/cam24")
    summary = tmp_path / "summary.json"
    proc = _Run(["--source", "topic:/cam24/camera/image_raw", "--namespace", "/g24", "--out", str(tmp_path / "o.json"),
                 "--summary", str(summary), "--set", "prefit.window=8", "--set", "prefit.stride=4",
                 "--set", "prefit.iterations=5", "--set", "ingest.reliable_input=true"])
    try:
        proc.wait_listening()
        frames = list(sequence_frames(seq))
        _publish(camera, executor, spin_until, frames[:8], period=0.1)
        spin_until(executor, lambda: False, timeout=0.5)
        proc.send_signal(signal.SIGTERM)
        stopped = time.monotonic()
        _publish(camera, executor, spin_until, frames[8:], period=0.02)
        out = proc.communicate(timeout=90)
        took = time.monotonic() - stopped
    finally:
        _clean_up(proc, camera)
    assert proc.returncode == 0, out
    assert took < 30.0, took
    s = json.loads(summary.read_text())
    ingest = s["stages"]["ingest"]
    assert s["frames_out"] == 8 and s["frames_in"] >= 9, out
    assert int(ingest.get("dropped: arrived after stop", "0")) >= 1, ingest
    assert s["frames_in"] == s["frames_out"] + s["dropped"]["ingest"] + s["dropped"]["prefit"]
    assert not any(s["lost"].values()), s["lost"]
    assert f"{s['frames_in']} frames in, 8 out" in out


def _pids_of(pattern: str) -> list[int]:
    """Processes whose command line contains ``pattern`` (procfs: no pgrep needed)."""
    pids = [int(p.name) for p in Path("/proc").glob("[0-9]*")]
    return [pid for pid in pids if pattern in _cmdline(pid)]


@pytest.mark.slow
@pytest.mark.parametrize("restart", [0, 1])
def test_a_killed_node_in_processes_mode_is_reported_and_the_exit_code_says_so(generated, tmp_path, ros_context,
                                                                              spin_until, restart):
    """Without --restart the run stops, writes what it has and exits 1; with it, the node is started
    again and the run goes on until SIGINT."""
    seq = BehaveSequence(generated[0])
    namespace = f"/gk{restart}"
    camera, executor = _camera(ros_context, f"/camk{restart}")
    out_file = tmp_path / "o.json"
    proc = _Run(["--source", f"topic:/camk{restart}/camera/image_raw", "--namespace", namespace, "--processes",
                 "--restart", str(restart), "--out", str(out_file), "--set", "prefit.window=8",
                 "--set", "prefit.stride=4", "--set", "prefit.iterations=5", "--set", "ingest.reliable_input=true"])

    def markers_pids() -> list[int]:
        return [pid for pid in _pids_of("node markers") if namespace + " " in _cmdline(pid) + " "]

    try:
        proc.wait_listening()
        frames = list(sequence_frames(seq))
        _publish(camera, executor, spin_until, frames[:8], period=0.1)
        first = markers_pids()
        assert len(first) == 1, first
        os.kill(first[0], signal.SIGKILL)
        killed = time.monotonic()
        if restart:
            assert spin_until(executor, lambda: markers_pids() not in ([], first), timeout=30.0)
            _publish(camera, executor, spin_until, frames[8:], period=0.1)
            proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=120)
        took = time.monotonic() - killed
    finally:
        _clean_up(proc, camera)
    assert f"node markers (pid {first[0]}) died (signal 9)" in out, out
    assert out_file.exists()  # what the rest of the graph had is written
    if restart:
        assert proc.returncode == 0 and "nodes restarted: markers (1x)" in out, out
    else:
        assert proc.returncode == 1 and "nodes that died: markers" in out, out
        assert took < 60.0, took


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@pytest.mark.slow
def test_a_bare_camera_is_tracked_through_the_detector(generated, tmp_path, ros_context, spin_until):
    """camera:TOPIC: a camera that publishes images alone; the detector makes the masks and
    keypoints, SIGINT flushes, every frame with a person comes out tracked."""
    import numpy as np

    seq = BehaveSequence(generated[0])
    camera, executor = _camera(ros_context, "/bare")
    ys, xs = np.nonzero(seq.frame(0).object_mask)
    out = tmp_path / "bare.json"
    proc = _Run(["--source", "camera:/bare/camera/image_raw", "--namespace", "/bareg", "--out", str(out),
                 "--object", seq.object_category, "--object-box",
                 f"{xs.min()},{ys.min()},{xs.max() - xs.min() + 1},{ys.max() - ys.min() + 1}",
                 "--set", "prefit.window=8", "--set", "prefit.stride=4", "--set", "prefit.iterations=5",
                 "--set", "detector.reliable_input=true", "--set", "detector.max_queue=64",
                 "--set", "ingest.reliable_input=true"])
    try:
        proc.wait_listening()
        images = [(stamp, [m for m in messages if m[0] == "camera/image_raw"]) for stamp, messages in
                  sequence_frames(seq)]
        _publish(camera, executor, spin_until, images, period=0.1)
        spin_until(executor, lambda: False, timeout=3.0)
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=120)
    finally:
        _clean_up(proc, camera)
    assert proc.returncode == 0, output
    results = load_results(out)
    assert [f.name for f in results.frames] == [f"t{seq.frame(i).stamp_ns * 1e-9:08.3f}" for i in range(len(seq))]
    assert all(f.valid and f.body["transl"][2] > 0.5 for f in results.frames), output
    assert "listening on /bare/camera/image_raw" in output
