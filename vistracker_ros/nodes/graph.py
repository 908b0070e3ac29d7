"""The runtime graph: which nodes, their parameters, and running them in one process or many.

``run_graph`` is what ``vistracker run`` does: it starts the stages (in this process, or
one ``vistracker node NAME`` process each), feeds them from the source, keeps the outputs
(results format, MCAP bag) and reports throughput and latency. Finite sources (a folder,
a bag) end when every frame has come out or the outputs stop; a live topic runs until
SIGINT or SIGTERM. Either way the stages flush what they hold before the graph stops.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["STAGES", "GraphError", "RunSummary", "configure_dds", "create_stage", "node_parameters", "run_graph",
           "run_node"]

# The stages of the graph in data-flow order; SIF-Net and the joint optimisation join when they land.
STAGES = ("ingest", "prefit", "markers")
ALL_NODES = STAGES + ("hvop",)


class GraphError(ValueError):
    """A source, node name or parameter the graph cannot use."""


def configure_dds() -> None:
    """Fast DDS with the shipped profile (large shared-memory segment), unless the user chose otherwise."""
    from vistracker_ros.config import config_dir

    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ and "FASTDDS_DEFAULT_PROFILES_FILE" not in os.environ:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(config_dir() / "fastdds.xml")


def node_parameters(name: str, config: dict | None = None, overrides: dict | None = None) -> dict[str, Any]:
    """A node's ``ros__parameters`` from the configuration, with ``overrides`` on top."""
    from vistracker_ros.config import load_config

    config = load_config() if config is None else config
    section = (config.get(name) or {}).get("ros__parameters") or {}
    return {**section, **(overrides or {})}


def create_stage(name: str, context, namespace: str = "", parameters: dict | None = None):
    from rclpy.parameter import Parameter

    if name not in ALL_NODES:
        raise GraphError(f"unknown node {name!r}; nodes are {', '.join(ALL_NODES)}")
    overrides = [Parameter(k, value=v) for k, v in (parameters or {}).items()]
    kwargs = {"context": context, "namespace": namespace, "parameter_overrides": overrides}
    if name == "ingest":
        from vistracker_ros.nodes.ingest_node import IngestNode
        return IngestNode(**kwargs)
    if name == "prefit":
        from vistracker_ros.nodes.prefit_node import PrefitNode
        return PrefitNode(**kwargs)
    if name == "markers":
        from vistracker_ros.nodes.markers_node import MarkersNode
        return MarkersNode(**kwargs)
    from vistracker_ros.nodes.hvop_node import HvopNode
    return HvopNode(**kwargs)


class _StopFlag:
    """SIGINT/SIGTERM set it; the loops check it, so every stage can flush before exiting."""

    def __init__(self) -> None:
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def __bool__(self) -> bool:
        return self.event.is_set()


def run_node(name: str, namespace: str = "", parameters: dict | None = None, ros_args: list[str] | None = None) -> int:
    """One stage alone in this process (``vistracker node NAME``), until SIGINT or SIGTERM."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    configure_dds()
    rclpy.init(args=["vistracker", "--ros-args", *(ros_args or [])] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopFlag()
    node = create_stage(name, rclpy.get_default_context(), namespace, node_parameters(name, overrides=parameters))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        node.finish()
        end = time.monotonic() + 0.5  # let the last publications leave
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


@dataclass
class RunSummary:
    """What a run did; latencies in milliseconds from a frame's publication by the source to its body output."""

    source: str
    processes: bool
    frames_in: int = 0
    frames_out: int = 0
    seconds: float = 0.0
    fps: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)
    image_size: tuple[int, int] | None = None
    stages: dict[str, dict[str, str]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        lat = ", ".join(f"{k} {v:.0f} ms" for k, v in self.latency_ms.items())
        size = f" at {self.image_size[0]}x{self.image_size[1]}" if self.image_size else ""
        return (f"{self.frames_out}/{self.frames_in} frames{size} in {self.seconds:.1f} s: {self.fps:.2f} frames/s "
                f"sustained; latency {lat or 'n/a'} ({'one process per node' if self.processes else 'one process'})")


def _parse_source(source: str) -> tuple[str, str]:
    kind, sep, where = source.partition(":")
    if not sep or kind not in ("behave", "bag", "topic") or not where:
        raise GraphError(f"source {source!r}: use behave:DIR, bag:FILE or topic:/camera/image_raw")
    if kind in ("behave", "bag") and not Path(where).exists():
        raise GraphError(f"source {source!r}: {where} does not exist")
    return kind, where


def _spawn(name: str, namespace: str, parameters: dict) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "vistracker_ros.cli.main", "node", name, "--params-json", json.dumps(parameters)]
    if namespace:
        cmd += ["--namespace", namespace]
    return subprocess.Popen(cmd, env=dict(os.environ))


def run_graph(source: str, out: Path | None = None, record: Path | None = None, processes: bool = False,
              rate: float = 0.0, namespace: str = "", frames: int | None = None,
              parameters: dict[str, dict] | None = None, max_in_flight: int | None = None,
              drain_timeout: float = 20.0, log=print) -> RunSummary:
    """Runs the graph on ``source`` (behave:DIR, bag:FILE or topic:TOPIC).

    ``rate``: replay speed relative to the stamps (1.0: real time; 0: as fast as the graph
    takes frames, with at most ``max_in_flight`` frames between the source and the outputs).
    ``parameters``: per-node overrides on top of the configuration file.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from vistracker_ros.nodes.recorder import BagRecorder, ResultsRecorder
    from vistracker_ros.nodes.sources import SourceNode, bag_frames, sequence_frames

    kind, where = _parse_source(source)
    params = {name: node_parameters(name, overrides=(parameters or {}).get(name)) for name in STAGES}
    seq = None
    if kind == "behave":
        from vistracker_ros.data.behave import BehaveSequence

        seq = BehaveSequence(where)
        if seq.object_category and not params["markers"].get("object"):
            params["markers"]["object"] = seq.object_template or seq.object_category
    if kind == "topic":
        params["ingest"]["image"] = where
    else:  # a replay must not lose frames to best-effort delivery, nor flush on a pause
        for name in STAGES:
            params[name]["reliable_input"] = (parameters or {}).get(name, {}).get("reliable_input", True)
            params[name].setdefault("input_depth", 100)
        params["prefit"]["flush_after"] = 1e9
    if max_in_flight is None:
        max_in_flight = int(params["prefit"].get("window", 64)) + 2 * int(params["prefit"].get("stride", 16)) + 8

    configure_dds()
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopFlag()
    children: list[subprocess.Popen] = []
    stages = []
    if processes:
        children = [_spawn(name, namespace, params[name]) for name in STAGES]
    else:
        stages = [create_stage(name, ctx, namespace, params[name]) for name in STAGES]
    recorder = ResultsRecorder(keep=out is not None or kind != "topic", context=ctx, namespace=namespace)
    bag = BagRecorder(record, context=ctx, namespace=namespace) if record else None
    src = SourceNode(clock=kind == "bag", context=ctx, namespace=namespace) if kind != "topic" else None
    executor = SingleThreadedExecutor(context=ctx)
    for node in (*stages, recorder, bag, src):
        if node is not None:
            executor.add_node(node)

    def spin_until(condition, timeout: float, stoppable: bool = True) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not (stoppable and stop):
            if condition():
                return True
            executor.spin_once(timeout_sec=0.01)
        return condition()

    summary = RunSummary(source=source, processes=processes)
    sent: dict[int, float] = {}
    names: dict[int, str] = {}
    try:
        full = ["/" + f"{namespace.strip('/')}/{name}".lstrip("/") for name in STAGES]  # the stages' full names

        def ready() -> bool:  # every stage reports its links up, and the source's topics are heard
            return (src is None or src.subscribed()) and all(recorder.connected(f) for f in full) and \
                recorder.count_publishers(recorder.resolve_topic_name("body/joint_states")) > 0

        if not spin_until(ready, 90.0) and not stop:
            raise GraphError("the graph's nodes did not come up within 90 s (no 'connected' on /diagnostics from "
                             + ", ".join(f for f in full if not recorder.connected(f)) + ")")
        if kind == "topic":
            log(f"listening on {where}; SIGINT or SIGTERM stops")
            while not stop:
                executor.spin_once(timeout_sec=0.1)
        else:
            from vistracker_ros.data.behave import frame_name

            stream = sequence_frames(seq, frames=frames) if seq is not None else bag_frames(where)
            t_start, first = time.perf_counter(), None
            for n, frame in enumerate(stream):
                if stop or (frames is not None and n >= frames):
                    break
                stamp = frame[0]
                first = stamp if first is None else first
                if rate > 0:
                    spin_until(lambda: time.perf_counter() - t_start >= (stamp - first) * 1e-9 / rate, 3600)
                else:
                    spin_until(lambda: len(sent) - recorder.count < max_in_flight, 3600)
                if summary.image_size is None:
                    img = next((m for t, _, m in frame[1] if t == "camera/image_raw"), None)
                    if img is not None and not isinstance(img, bytes):
                        summary.image_size = (img.width, img.height)
                src.publish_frame(frame)
                sent[stamp] = time.perf_counter()
                names[stamp] = frame_name(stamp * 1e-9)
                executor.spin_once(timeout_sec=0)
            # End of stream. Once every frame has reached the prefit (the stages' /diagnostics say so),
            # the stages finish: they fit what they still hold and publish it. Flushing at the end of
            # the stream, not after an idle time, keeps a replay's results independent of timing.
            last_sent = time.perf_counter()
            ingest, prefit = full[0], full[1]

            settled: list[tuple[float, str]] = []  # the ingest's reports after the last frame: (when, processed)

            def delivered() -> bool:
                """The ingest got every image and forwarded all it will (two reports agree), the prefit got those."""
                got, fwd = recorder.stage_values.get(ingest, {}), recorder.stage_values.get(prefit, {})
                heard = recorder.stage_heard.get(ingest, 0.0)
                if heard > last_sent + 0.5 and (not settled or settled[-1][0] != heard):
                    settled.append((heard, got.get("processed", "")))
                return (len(settled) >= 2 and settled[-1][1] == settled[-2][1]
                        and int(got.get("received", -1)) >= len(sent)
                        and recorder.stage_heard.get(prefit, 0.0) > heard - 1.0
                        and int(fwd.get("received", -1)) >= int(settled[-1][1]))

            spin_until(lambda: recorder.count >= len(sent) or delivered(), drain_timeout)
    finally:
        for child in children:
            child.send_signal(signal.SIGINT)
        for node in stages:
            node.finish()
        # The flushed frames come out after the stages' last fit: wait until every frame is out, or
        # the children have exited and the outputs have gone quiet.
        t_finish = time.perf_counter()

        def flushed() -> bool:
            if bag is not None and bag.per_topic.get(recorder.resolve_topic_name("body/joint_states"), 0) \
                    < recorder.count:
                return False  # the bag has not written what the results have
            if kind != "topic" and recorder.count >= len(sent):
                return True
            if stages:  # in this process the prefit's own count says how many bodies are on their way
                return recorder.count >= stages[STAGES.index("prefit")].stats.processed
            last = max([t_finish, *recorder.arrival.values()])
            return all(c.poll() is not None for c in children) and time.perf_counter() - last > 2.0

        spin_until(flushed, drain_timeout, stoppable=False)
        for child in children:
            try:
                child.wait(timeout=30)
            except subprocess.TimeoutExpired:
                child.kill()
        if kind == "topic":
            names = {s: f"t{s * 1e-9:08.3f}" for s in recorder.bodies}
        summary.frames_in = len(sent) if kind != "topic" else recorder.count
        summary.frames_out = recorder.count
        summary.stages = {name: recorder.stage_values.get(f, {}) for name, f in zip(STAGES, full)}
        arrivals = [recorder.arrival[s] for s in recorder.bodies]
        if sent and arrivals:
            summary.seconds = max(arrivals) - min(sent.values())
            summary.fps = summary.frames_out / summary.seconds if summary.seconds > 0 else 0.0
            lat = 1000 * np.array([recorder.arrival[s] - sent[s] for s in recorder.bodies if s in sent])
            if len(lat):
                summary.latency_ms = {"p50": float(np.percentile(lat, 50)), "p90": float(np.percentile(lat, 90)),
                                      "max": float(lat.max())}
        if out is not None:
            from vistracker_ros.results import save_results

            results = recorder.results(names, "anny", seq.object_category if seq else None, seq.fps if seq else None)
            log(f"results → {save_results(results, out)}")
        if bag is not None:
            bag.close()
            log(f"recorded {bag.count} messages → {record}")
        for node in (*stages, recorder, bag, src):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return summary
