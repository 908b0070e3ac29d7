"""The runtime graph replaying a short generated sequence: in one process and one process
per node, from the folder and from a bag written by `data to-bag`; a separate subscriber
gets one body per frame with the frame's stamp."""
from __future__ import annotations

import threading

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.nodes.graph import run_graph
from vistracker_ros.nodes.stage import RELIABLE
from vistracker_ros.results import load_results

# Every test here shares the replays of one module fixture (about a minute).
pytestmark = pytest.mark.slow

# No flush_after here: a replay flushes at the end of the stream, and a user's flush_after
# wins over the replay's; an idle flush after 0.5 s came when the machine was busy, and the
# processes' bodies then differed by 0.03 rad (one run in six of this file and test_live.py).
SMALL = {"prefit": {"window": 8, "stride": 4, "iterations": 5}}


class _Listener:
    """A subscriber in a context of its own, spinning on a thread while the graph runs."""

    def __init__(self, namespace: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("listener", namespace=namespace, context=self.ctx)
        self.got: list[JointState] = []
        self.node.create_subscription(JointState, "body/joint_states", self.got.append,
                                      RELIABLE)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.done.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for(self, count: int, timeout: float = 20.0) -> None:
        """Until ``count`` messages came or ``timeout`` seconds passed: the graph returns once its
        own collector has every frame, while on a busy machine this thread may not have taken
        the last ones from its queue yet (5 of 16 had been, in one run of twelve)."""
        import time

        deadline = time.monotonic() + timeout
        while len(self.got) < count and time.monotonic() < deadline:
            time.sleep(0.05)

    def close(self) -> None:
        import rclpy

        self.done.set()
        self.thread.join()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def replays(generated, tmp_path_factory):
    """Results of the folder in one process, the folder with --processes, and its bag."""
    from vistracker_ros.nodes.sources import sequence_to_bag

    folder, _ = generated
    tmp = tmp_path_factory.mktemp("graph")
    out, heard = {}, {}
    bag = tmp / "seq_bag"
    assert sequence_to_bag(BehaveSequence(folder), bag) == 16
    for name, source, processes in (("folder", f"behave:{folder}", False), ("processes", f"behave:{folder}", True),
                                    ("bag", f"bag:{bag}", False)):
        # A bag does not name its object, nor its camera's height and pitch; the folder does
        # (info.json), and for the bag they are given as a user would (--set).
        seq = BehaveSequence(folder)
        spec = seq.object_category if name == "bag" else ""
        parameters = SMALL if name != "bag" else {"prefit": {**SMALL["prefit"], **seq.known_floor()}}
        listener = _Listener(f"/{name}")
        try:
            # The replay waits for the listener (a subscriber outside the graph) before the first frame.
            summary = run_graph(source, out=tmp / f"{name}.json", processes=processes, namespace=f"/{name}",
                                record=tmp / f"{name}.mcap" if name == "folder" else None,
                                parameters=parameters, drain_timeout=10.0, log=lambda *_: None, subscribers=1,
                                object_spec=spec)
            listener.wait_for(summary.frames_out)
        finally:
            listener.close()
        out[name], heard[name] = (load_results(tmp / f"{name}.json"), summary), listener.got
    return folder, out, heard, tmp


@pytest.mark.parametrize("name", ["folder", "processes", "bag"])
def test_one_output_per_frame_with_its_stamp(replays, name):
    folder, out, heard, _ = replays
    seq = BehaveSequence(folder)
    stamps = [seq.frame(i).stamp_ns for i in range(len(seq))]
    got = heard[name]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got] == stamps
    assert all(m.header.frame_id == "camera" for m in got)
    results, summary = out[name]
    assert summary.frames_in == summary.frames_out == 16 and summary.fps > 0
    # The outputs' own rate leaves out the pipeline's fill (the windows before the first output).
    assert summary.output_fps > summary.fps
    lat = summary.latency_ms
    assert lat["p50_first_quarter"] <= lat["max"] and lat["p50_last_quarter"] <= lat["max"]
    assert "from the first out to the last" in summary.text()
    # Every stage's final /diagnostics counts every frame, the last stage's too.
    for stage in ("ingest", "prefit", "sifnet", "hvop", "joint", "markers"):
        assert summary.stages[stage]["processed"] == "16", (stage, summary.stages[stage])
    assert [f.name for f in results.frames] == seq.frames and all(f.valid for f in results.frames)


@pytest.mark.parametrize("name", ["folder", "processes", "bag"])
def test_the_graph_estimates_the_object_from_the_image_alone(replays, name):
    """No upstream object poses: SIF-Net and HVOP-Net give every frame one, near the truth."""
    folder, out, _, _ = replays
    results, _ = out[name]
    gt = BehaveSequence(folder).ground_truth()
    assert all(f.object_rotation is not None and f.object_visibility is not None for f in results.frames)
    # Placed relative to the body it is given (the short prefit here is far off in depth).
    gap = [np.linalg.norm((f.object_translation - f.body["transl"]) - (g.object_translation - g.body["transl"]))
           for f, g in zip(results.frames, gt.frames)]
    assert np.median(gap) < 0.3, gap


def test_replays_give_the_same_results(replays):
    _, out, _, _ = replays
    ref = out["folder"][0]
    for name in ("processes", "bag"):
        for a, b in zip(ref.frames, out[name][0].frames):
            for key in ("global_orient", "body_pose", "transl", "shape"):
                np.testing.assert_allclose(a.body[key], b.body[key], atol=1e-6, err_msg=f"{name} {a.name} {key}")
            # A replay depends on nothing but its inputs (no time bounds, no idle flushes, the same
            # network weights in every process): in this process the bag's objects are the folder's
            # to rounding. The node processes start fresh; in a full run the tests before this one
            # leave some state of this process changed (not its torch thread count, which conftest
            # restores), and the joint optimisation's line searches carry the float differences to
            # millimetres and tenths of a degree (0.009 in a rotation entry, seen in a full run).
            atol = 1e-4 if name == "bag" else 0.05
            np.testing.assert_allclose(a.object_rotation, b.object_rotation, atol=atol, err_msg=f"{name} {a.name}")
            np.testing.assert_allclose(a.object_translation, b.object_translation, atol=atol, err_msg=f"{name} {a.name}")


def test_results_score_against_the_ground_truth(replays, tmp_path):
    import json

    from vistracker_ros.cli.main import main

    folder, _, _, tmp = replays
    assert main(["eval", "--pred", str(tmp / "folder.json"), "--gt", str(folder), "--json",
                 str(tmp_path / "m.json")]) == 0
    metrics = json.loads((tmp_path / "m.json").read_text())
    # Every frame is scored (the graph's stamps come from the folder names, the truth's are exact).
    assert metrics["frames"] == 16 and metrics["missing"] == 0 and not metrics["missing_frames"]
    assert 0.0 < metrics["smpl_cd_w1"] < 20.0


def test_record_writes_the_outputs_to_an_mcap_bag(replays):
    from rclpy.serialization import deserialize_message

    from vistracker_ros.nodes.bags import read_bag

    _, out, _, tmp = replays
    files = list((tmp / "folder.mcap").glob("*.mcap"))
    assert len(files) == 1 and files[0].read_bytes()[:8] == b"\x89MCAP0\r\n"
    bodies = [(t, d) for t, _, _, d in read_bag(tmp / "folder.mcap") if t == "/folder/body/joint_states"]
    stamps = [f.stamp_ns for f in out["folder"][0].frames]
    decoded = [deserialize_message(d, JointState) for _, d in bodies]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in decoded] == stamps
    topics = {t for t, _, _, _ in read_bag(tmp / "folder.mcap")}
    assert {"/folder/body/pose", "/folder/markers", "/diagnostics"} <= topics


def test_frames_without_a_person_in_view_are_counted_not_published(generated, tmp_path, with_keypoint_confidence):
    folder, _ = generated
    # In the first three frames the detector is unsure of every keypoint (confidence 0.1, under
    # the prefit's 0.2): the ingest passes them on (only a frame with none above 0 is
    # dropped there), the prefit fits them with the rest and publishes no body for them.
    copy = with_keypoint_confidence(folder, tmp_path / "nobody_first", 3, 0.1)
    seq = BehaveSequence(copy)
    listener = _Listener("/nobody")
    try:
        summary = run_graph(f"behave:{copy}", out=tmp_path / "out.json", namespace="/nobody", parameters=SMALL,
                            drain_timeout=10.0, log=lambda *_: None)
    finally:
        listener.close()
    stamps = [seq.frame(i).stamp_ns for i in range(len(seq))]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in listener.got] == stamps[3:]
    prefit = summary.stages["prefit"]
    assert prefit["received"] == "16" and prefit["processed"] == "13"
    assert prefit["dropped: no person in view"] == "3"
    assert [f.valid for f in load_results(tmp_path / "out.json").frames] == [False] * 3 + [True] * 13


def test_the_executor_is_the_events_one_and_falls_back_where_stderr_is_no_file(ros_context, monkeypatch):
    import io
    import sys

    from rclpy.executors import SingleThreadedExecutor

    from vistracker_ros.nodes.graph import make_executor

    monkeypatch.setattr(sys, "stderr", sys.__stderr__)
    assert type(make_executor(ros_context)).__name__ == "EventsExecutor"
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    executor = make_executor(ros_context)
    assert isinstance(executor, SingleThreadedExecutor)
    executor.spin_once(timeout_sec=0)   # usable


def test_a_second_publisher_on_the_graphs_topics_stops_the_run_before_its_first_frame(generated, tmp_path):
    """Another graph (here one stray node) in the same namespace and ROS domain publishing on a
    stage's output: the run names the topic and sends nothing, instead of mixing its messages."""
    import rclpy
    from rclpy.context import Context

    from vistracker_ros.nodes.graph import GraphError

    folder, _ = generated
    ctx = Context()
    rclpy.init(context=ctx)
    stray = rclpy.create_node("prefit", namespace="/twice", context=ctx)
    stray.create_publisher(JointState, "body/joint_states_prefit", RELIABLE)
    try:
        with pytest.raises(GraphError, match="/twice/body/joint_states_prefit \\(2 publishers, 1 of them"):
            run_graph(f"behave:{folder}", out=tmp_path / "out.json", namespace="/twice", parameters=SMALL,
                      drain_timeout=10.0, log=lambda *_: None)
    finally:
        stray.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert not (tmp_path / "out.json").exists()
