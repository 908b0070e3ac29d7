"""`vistracker run` on a live topic: frames published by a camera-like node are tracked, and
SIGINT stops the graph cleanly with the frames still in the window flushed into --out."""
from __future__ import annotations

import pytest

import os
import signal
import subprocess
import sys
import time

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
    proc = subprocess.Popen([sys.executable, "-m", "vistracker_ros.cli.main", "run", "--source",
                             "topic:/live/camera/image_raw", "--namespace", "/livegraph", "--out", str(out),
                             "--set", "prefit.window=8", "--set", "prefit.stride=4", "--set", "prefit.iterations=5",
                             "--set", "prefit.flush_after=1000",
                             "--set", "ingest.reliable_input=true"], env=dict(os.environ))
    try:
        assert spin_until(executor, camera.subscribed, timeout=60.0)
        spin_until(executor, lambda: False, timeout=1.5)  # the graph reports itself connected
        for frame in sequence_frames(seq):
            camera.publish_frame(frame)
            spin_until(executor, lambda: False, timeout=0.05)
        assert spin_until(executor, lambda: len(heard) >= 8, timeout=30.0), len(heard)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        camera.destroy_node()
    results = load_results(out)
    assert [f.name for f in results.frames] == seq.frames
    assert all(f.valid and f.body["transl"][2] > 0.5 for f in results.frames)
