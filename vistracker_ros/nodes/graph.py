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

from vistracker_ros.errors import VistrackerError

__all__ = ["GraphError", "RunSummary", "configure_dds", "create_stage", "make_executor", "node_parameters",
           "node_parameters_under", "run_graph", "run_node"]


class GraphError(VistrackerError, ValueError):
    """A source, node name or parameter the graph cannot use."""


def configure_dds() -> None:
    """Fast DDS with the shipped profile (large shared-memory segment), unless the user chose otherwise."""
    from vistracker_ros.config import config_dir

    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ and "FASTDDS_DEFAULT_PROFILES_FILE" not in os.environ:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(config_dir() / "fastdds.xml")


def node_parameters(name: str, config: dict | None = None, overrides: dict | None = None) -> dict[str, Any]:
    """A node's parameters: the configuration's ``body`` section (as ``body_model`` and
    ``body_model_path``), its ``NAME: ros__parameters:`` section, then ``overrides`` on top."""
    from vistracker_ros.config import body_model_config, load_config, stage_parameters

    config = load_config() if config is None else config
    body_model, body_path = body_model_config(config)
    return {"body_model": body_model, "body_model_path": body_path or "", **stage_parameters(name, config),
            **(overrides or {})}


def create_stage(name: str, context, namespace: str = "", parameters: dict | None = None):
    from rclpy.parameter import Parameter

    from vistracker_ros.nodes.stages import declaration

    decl = declaration(name)
    overrides = [Parameter(k, value=v) for k, v in (parameters or {}).items()]
    return decl.create(context=context, namespace=namespace, parameter_overrides=overrides)


def node_parameters_under(ros_args: list[str] | None, name: str, overrides: dict | None = None) -> dict[str, Any]:
    """``node_parameters`` less those that ``-p name:=value`` (or ``node:name:=value``) sets among
    the ROS arguments: rclpy lets a node's parameter_overrides win over the command line, and
    the command line must win over the configuration."""
    ros_args = ros_args or []
    given = {value.split(":=", 1)[0].rsplit(":", 1)[-1]
             for flag, value in zip(ros_args, ros_args[1:]) if flag in ("-p", "--param") and ":=" in value}
    return {k: v for k, v in node_parameters(name, overrides=overrides).items() if k not in given}


class _StopFlag:
    """SIGINT/SIGTERM set it; the loops check it, so every stage can flush before exiting."""

    def __init__(self) -> None:
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def __bool__(self) -> bool:
        return self.event.is_set()


def _freeze_startup_objects() -> None:
    """Moves what the nodes loaded (models, weights, message types) out of the garbage
    collector's reach: a frame's messages (the markers' 7 000 points) start collections that
    would otherwise walk all of it each time, a fifth of the markers node's time."""
    import gc

    gc.collect()
    gc.freeze()


def make_executor(context=None):
    """The executor every vistracker process spins: rclpy's EventsExecutor, whose wait loop is
    C++. The Python SingleThreadedExecutor rebuilds its wait set at every message (its cost:
    docs/benchmarks.md, "Runtime throughput"). Where ``sys.stderr`` is no file (pytest's
    capsys, a notebook), the Python one: EventsExecutor's constructor enables faulthandler on
    it and fails there."""
    import io

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    try:
        return EventsExecutor(context=context)
    except io.UnsupportedOperation:
        return SingleThreadedExecutor(context=context)


def run_node(name: str, namespace: str = "", parameters: dict | None = None, ros_args: list[str] | None = None) -> int:
    """One stage alone in this process (``vistracker node NAME``), until SIGINT or SIGTERM."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    configure_dds()
    rclpy.init(args=["vistracker", "--ros-args", *(ros_args or [])] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopFlag()
    node = create_stage(name, rclpy.get_default_context(), namespace, node_parameters_under(ros_args, name, parameters))
    _freeze_startup_objects()
    executor = make_executor()
    executor.add_node(node)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        node.finish()
        node.publish_diagnostics()  # the final counts, for whoever summarises the run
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
    fps: float = 0.0            # frames out over ``seconds``: from the first frame in to the last out
    output_fps: float = 0.0     # the outputs' own rate, first to last (the pipeline's fill, its latency, left out)
    # p50, p90, max, and the p50 of the first and of the last quarter of the frames (the last
    # higher: the graph fell behind its source)
    latency_ms: dict[str, float] = field(default_factory=dict)
    image_size: tuple[int, int] | None = None
    stages: dict[str, dict[str, str]] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)   # stage → frames it dropped (any reason)
    lost: dict[str, int] = field(default_factory=dict)      # topic → messages published and never received
    dead: list[str] = field(default_factory=list)           # nodes whose process ended on its own
    restarts: dict[str, int] = field(default_factory=dict)  # node → times its process was started again

    def to_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        lat = ", ".join(f"{k} {self.latency_ms[k]:.0f} ms" for k in ("p50", "p90", "max") if k in self.latency_ms)
        if "p50_last_quarter" in self.latency_ms:
            lat += (f" (p50 of the first / last quarter of the frames {self.latency_ms['p50_first_quarter']:.0f} / "
                    f"{self.latency_ms['p50_last_quarter']:.0f} ms)")
        size = f" at {self.image_size[0]}x{self.image_size[1]}" if self.image_size else ""
        line = (f"{self.frames_in} frames in, {self.frames_out} out{size} in {self.seconds:.1f} s: {self.fps:.2f} "
                f"frames/s from the first in to the last out, {self.output_fps:.2f} from the first out to the last; "
                f"latency {lat or 'n/a'} ({'one process per node' if self.processes else 'one process'})")
        drops = ", ".join(f"{name} {n}" for name, n in self.dropped.items() if n)
        lost = ", ".join(f"{topic} {n}" for topic, n in self.lost.items() if n)
        return (line + (f"\ndropped frames: {drops} (reasons on /diagnostics and in the log)" if drops else "")
                + (f"\nlost messages: {lost}" if lost else "")
                + (f"\nnodes that died: {', '.join(self.dead)}" if self.dead else "")
                + (f"\nnodes restarted: {', '.join(f'{n} ({k}x)' for n, k in self.restarts.items())}"
                   if self.restarts else ""))


def _parse_source(source: str) -> tuple[str, str]:
    kind, sep, where = source.partition(":")
    if not sep or kind not in ("behave", "bag", "topic", "video", "camera") or not where:
        raise GraphError(f"source {source!r}: use behave:DIR, bag:FILE, video:FILE, topic:/camera/image_raw "
                         "(masks and keypoints beside it) or camera:/camera/image_raw (images alone)")
    if kind in ("behave", "bag", "video") and not Path(where).exists():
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
              drain_timeout: float = 20.0, log=print, subscribers: int = 0,
              start_delay: float = 0.0, restart: int = 0, object_spec: str = "", object_box: str = "",
              fov_deg: float = 0.0) -> RunSummary:
    """Runs the graph on ``source`` (behave:DIR, bag:FILE, video:FILE, topic:TOPIC or camera:TOPIC;
    the last two are live; a video's and a bare camera's masks and keypoints come from the
    detector stage).

    ``rate``: replay speed relative to the stamps (1.0: real time; 0: as fast as the graph
    takes frames, with at most ``max_in_flight`` frames between the source and the outputs).
    ``parameters``: per-node overrides on top of the configuration file.
    The outputs are volatile, so a subscriber the stages have not yet discovered misses the
    first frames: a replay first waits (up to 30 s) for ``subscribers`` nodes outside the
    graph to subscribe to its outputs, then ``start_delay`` seconds. With ``processes``, a node
    process that dies stops the run, unless ``restart`` > 0: then it is started again, up to
    that many times per node. ``object_spec``: the object's category or mesh file for the
    stages that fit or draw it, where the source does not name it (a bag, a live topic).
    ``object_box``: "x,y,w,h" (px) of the object in the first frame, where the detector tracks
    its mask; ``fov_deg``: the camera's horizontal field of view where no camera_info comes.
    """
    from vistracker_ros.nodes.stages import DETECTED_SOURCES

    if object_box and _parse_source(source)[0] not in DETECTED_SOURCES:
        log(f"warning: --object-box is for video: and camera: sources (their detector tracks the object's mask); "
            f"{source} brings its own masks: ignored")
    run = _GraphRun(source, out, record, processes, namespace, parameters, max_in_flight, drain_timeout, log, rate,
                    restart, object_spec, object_box, fov_deg)
    started = False
    try:
        run.wait_until_connected()
        run.check_publishers()
        started = True
        if subscribers > 0 and not run.spin_until(lambda: run.outside_subscribers() >= subscribers, 30.0):
            log(f"warning: {run.outside_subscribers()} of the {subscribers} expected subscribers to the outputs "
                "appeared within 30 s; going on")
        if subscribers > 0 or start_delay > 0:
            # Discovery is not yet matching: give the stages' publishers a moment to match them.
            end = time.monotonic() + max(start_delay, 1.0 if subscribers > 0 else 0.0)
            run.spin_until(lambda: time.monotonic() >= end, end - time.monotonic() + 1.0)
        if run.live:
            log(f"listening on {run.where}; SIGINT or SIGTERM stops")
            run.listen()
        else:
            run.replay(rate, frames)
    finally:
        run.finish()
        # A run refused before its first frame writes no results (--out, --record): it has none.
        summary = run.summarise() if started else None
        run.close()
    return summary


class _GraphRun:
    """One run: the stages (here or in child processes), the source, the recorders and their executor."""

    def __init__(self, source: str, out: Path | None, record: Path | None, processes: bool, namespace: str,
                 parameters: dict[str, dict] | None, max_in_flight: int | None, drain_timeout: float, log,
                 rate: float = 0.0, restart: int = 0, object_spec: str = "", object_box: str = "",
                 fov_deg: float = 0.0) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions

        from vistracker_ros.nodes.recorder import BagRecorder, ResultsRecorder
        from vistracker_ros.nodes.sources import SourceNode
        from vistracker_ros.nodes.stages import graph_for

        self.kind, self.where = _parse_source(source)
        self.live = self.kind in ("topic", "camera")
        self.out, self.record, self.drain_timeout, self.log = out, record, drain_timeout, log
        self.graph = graph_for(self.kind)
        self.names_in_graph = [d.name for d in self.graph]
        # The stage whose output the results are recorded from (its processed count is the run's output).
        self.final = next(d.name for d in reversed(self.graph) if ResultsRecorder.TOPIC in d.outputs)
        self.object_stage = next((d.name for d in reversed(self.graph) if ResultsRecorder.OBJECT_TOPIC in d.outputs), None)
        self.params = self._parameters(parameters or {}, max_in_flight, rate, object_spec, object_box, fov_deg)
        self.summary = RunSummary(source=source, processes=processes)
        self.sent: dict[int, float] = {}   # stamp → when the source published it (perf_counter s)
        self.names: dict[int, str] = {}    # stamp → frame name
        # The stages' full names, as their /diagnostics report them.
        self.full = {name: "/" + f"{namespace.strip('/')}/{name}".lstrip("/") for name in self.names_in_graph}

        configure_dds()
        self.ctx = Context()
        rclpy.init(context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.stop = _StopFlag()
        self.children = [_spawn(n, namespace, self.params[n]) for n in self.names_in_graph] if processes else []
        self.dead: list[str] = []       # nodes whose process ended on its own
        self.stopping: set[str] = set()  # nodes sent SIGINT by finish()
        self.restart, self.namespace = restart, namespace  # restarts allowed per node
        self.stages = {} if processes else {n: create_stage(n, self.ctx, namespace, self.params[n])
                                            for n in self.names_in_graph}
        _freeze_startup_objects()
        keep = out is not None or not self.live
        # On a live topic the run hears the camera's images too: when each frame came in, for latency.
        image = self.params[self.names_in_graph[0]].get("image", self.where) if self.live else None
        self.recorder = ResultsRecorder(keep=keep, image_topic=image, context=self.ctx, namespace=namespace)
        self.bag = BagRecorder(record, context=self.ctx, namespace=namespace) if record else None
        self.src = (SourceNode(clock=self.kind == "bag", context=self.ctx, namespace=namespace)
                    if not self.live else None)
        self.executor = make_executor(self.ctx)
        for node in self._nodes():
            self.executor.add_node(node)

    def _parameters(self, overrides: dict[str, dict], max_in_flight: int | None, rate: float,
                    object_spec: str = "", object_box: str = "", fov_deg: float = 0.0) -> dict[str, dict]:
        """The stages' parameters for this source: the configuration, what each stage's
        declaration sets for a replay or a live topic, and the user's ``overrides`` over all."""
        from vistracker_ros.nodes.stages import RunContext

        unknown = sorted(set(overrides) - set(self.names_in_graph))
        if unknown:
            raise GraphError(f"parameters given for {', '.join(unknown)}, which the graph does not run "
                             f"({', '.join(self.names_in_graph)})")
        params = {d.name: node_parameters(d.name, overrides=overrides.get(d.name)) for d in self.graph}
        # More than the stages hold, so the source never waits on a window.
        self.max_in_flight = (sum(d.holds(params[d.name]) for d in self.graph) + 8
                              if max_in_flight is None else max_in_flight)
        self.seq = None
        if self.kind == "behave":
            from vistracker_ros.data.behave import BehaveSequence

            self.seq = BehaveSequence(self.where)
        ctx = RunContext(self.kind, self.where, self.seq, rate, self.max_in_flight, object_spec, object_box, fov_deg)
        for d in self.graph:
            mine, given = params[d.name], overrides.get(d.name, {})
            if self.live:
                run_params = d.live(mine, ctx)
            else:  # a replay must not lose frames to best-effort delivery
                # Deeper than the frames in flight: a busy executor must not see queued inputs overwritten.
                run_params = {"reliable_input": True, "input_depth": max(100, self.max_in_flight,
                                                                         int(mine.get("input_depth", 0))),
                              **d.replay(mine, ctx)}
            mine.update({k: v for k, v in run_params.items() if k not in given})
        return params

    def check_publishers(self) -> None:
        """Raises GraphError where a topic this run publishes on has more publishers than this run
        has there: a second graph in the same namespace and ROS domain (or a stray node) whose
        messages would mix with this run's, and take this run's frames. Discovery of a publisher
        started long before is complete by the time the stages report themselves connected."""
        rec = self.recorder
        ours: dict[str, int] = {}
        source = [rec.resolve_topic_name(t) for t in self.src.topics()] if self.src is not None else []
        for name in (*source, *self._output_topics()):
            ours[name] = ours.get(name, 0) + 1
        extra = {name: n for name in ours if (n := rec.count_publishers(name)) > ours[name]}
        if extra:
            listed = ", ".join(f"{name} ({n} publishers, {ours[name]} of them this run's)" for name, n in extra.items())
            raise GraphError(f"other nodes publish on this run's topics: {listed}. Another vistracker graph in the "
                             f"namespace '{self.namespace or '/'}' and this ROS domain? Its messages would mix with "
                             "this run's. Stop it, or give this run another --namespace or ROS_DOMAIN_ID.")

    def outside_subscribers(self) -> int:
        """Nodes outside this graph subscribed to any of the stages' outputs."""
        rec, ours = self.recorder, {n.get_name() for n in self._nodes()} | set(self.names_in_graph)
        nodes = set()
        for topic in set(self._output_topics()):
            for info in rec.get_subscriptions_info_by_topic(topic):
                if info.node_name not in ours:
                    nodes.add((info.node_namespace, info.node_name))
        return len(nodes)

    def _output_topics(self) -> list[str]:
        """Every stage's outputs, resolved in the run's namespace, once per stage publishing each."""
        return [self.recorder.resolve_topic_name(t) for d in self.graph for t in d.outputs]

    def _nodes(self) -> list:
        return [n for n in (*self.stages.values(), self.recorder, self.bag, self.src) if n is not None]

    def spin_until(self, condition, timeout: float, stoppable: bool = True) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not (stoppable and self.stop):
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
            self._check_children()
        return condition()

    def _check_children(self) -> None:
        """A node process that ended without being asked to is reported by name, and the run
        stops taking frames (as on SIGTERM): what the rest holds is flushed and written."""
        for i, (name, child) in enumerate(zip(self.names_in_graph, self.children)):
            code = child.poll()
            if code is None or name in self.dead or name in self.stopping:
                continue
            how = f"signal {-code}" if code < 0 else f"exit code {code}"
            restarts = self.summary.restarts.get(name, 0)
            if restarts < self.restart and not self.stop:
                self.children[i] = _spawn(name, self.namespace, self.params[name])
                self.summary.restarts[name] = restarts + 1
                self.log(f"error: node {name} (pid {child.pid}) died ({how}); restarted it as pid "
                         f"{self.children[i].pid} (restart {restarts + 1} of {self.restart})")
                continue
            self.dead.append(name)
            self.log(f"error: node {name} (pid {child.pid}) died ({how}); stopping the run, writing what it has")
            self.stop.event.set()

    def wait_until_connected(self, timeout: float = 90.0) -> None:
        """Every stage reports its links up on /diagnostics, and the source's topics are heard;
        frames sent before that would be lost."""
        rec = self.recorder

        def ready() -> bool:
            return ((self.src is None or self.src.subscribed()) and all(rec.connected(f) for f in self.full.values())
                    and rec.count_publishers(rec.resolve_topic_name(rec.TOPIC)) > 0)

        if not self.spin_until(ready, timeout) and not self.stop:
            missing = ", ".join(f for f in self.full.values() if not rec.connected(f))
            raise GraphError(f"the graph's nodes did not come up within {timeout:.0f} s (no 'connected' on "
                             f"/diagnostics from {missing})")

    def listen(self) -> None:
        while not self.stop:
            self.executor.spin_once(timeout_sec=0.1)
            self._check_children()

    def replay(self, rate: float, frames: int | None) -> None:
        from vistracker_ros.data.behave import frame_name
        from vistracker_ros.nodes.sources import bag_frames, sequence_frames, video_frames

        stream = (sequence_frames(self.seq, frames=frames) if self.seq is not None else
                  video_frames(self.where, log=self.log) if self.kind == "video" else bag_frames(self.where))
        t_start, first = time.perf_counter(), None
        max_in_flight = self.max_in_flight
        for n, frame in enumerate(stream):
            if self.stop or (frames is not None and n >= frames):
                break
            stamp = frame[0]
            first = stamp if first is None else first
            if rate > 0:
                self.spin_until(lambda: time.perf_counter() - t_start >= (stamp - first) * 1e-9 / rate, 3600)
            # Frames lost on the way (best-effort input) never come out: after drain_timeout
            # without room the source goes on, so a replay cannot hang on them.
            elif not self.spin_until(lambda: len(self.sent) - self.recorder.count - self._dropped() < max_in_flight,
                                     self.drain_timeout):
                self.log(f"no output for {self.drain_timeout:.0f} s with {max_in_flight} frames in flight: "
                         "going on (see the drops on /diagnostics)")
            if self.summary.image_size is None:
                img = next((m for t, _, m in frame[1] if t == "camera/image_raw"), None)
                if img is not None and not isinstance(img, bytes):
                    self.summary.image_size = (img.width, img.height)
            self.src.publish_frame(frame)
            self.sent[stamp] = time.perf_counter()
            self.names[stamp] = frame_name(stamp * 1e-9)
            self.executor.spin_once(timeout_sec=0)
        # The stages finish (fit what they hold and publish it) at the end of the stream, once every
        # frame has reached them, not after an idle time: a replay's results do not depend on timing.
        self._last_sent = time.perf_counter()
        self._first_reports: list[tuple[float, str]] = []
        self.spin_until(lambda: self.recorder.count >= len(self.sent) or self._delivered(), self.drain_timeout)

    def _delivered(self) -> bool:
        """The first stage got every image and forwarded all it will (two reports agree), the second got those."""
        rec, first, second = self.recorder, self.full[self.names_in_graph[0]], self.full[self.names_in_graph[1]]
        got, fwd = rec.stage_values.get(first, {}), rec.stage_values.get(second, {})
        heard, reports = rec.stage_heard.get(first, 0.0), self._first_reports
        if heard > self._last_sent + 0.5 and (not reports or reports[-1][0] != heard):
            reports.append((heard, got.get("processed", "")))
        return (len(reports) >= 2 and reports[-1][1] == reports[-2][1] and int(got.get("received", -1)) >= len(self.sent)
                and rec.stage_heard.get(second, 0.0) > heard - 1.0 and int(fwd.get("received", -1)) >= int(reports[-1][1]))

    def _dropped(self) -> int:
        """Frames the stages that drop whole frames have reported dropped (by /diagnostics), e.g.
        with no person in view: they never come out."""
        return sum(max(self._count(d.name, "dropped"), 0) for d in self.graph if d.drops_frames)

    def _reported(self, stage: str, key: str) -> int:
        """A stage's counter as its last /diagnostics gave it; −1 if none came yet."""
        value = self.recorder.stage_values.get(self.full[stage], {}).get(key, "")
        return int(value) if value.isdigit() else -1

    def _values(self, stage: str) -> dict[str, str]:
        """A stage's /diagnostics values: its own now for a stage in this process, else as last reported."""
        if stage in self.stages:
            return self.stages[stage].diagnostic_values()
        return self.recorder.stage_values.get(self.full[stage], {})

    def _count(self, stage: str, key: str) -> int:
        """A stage's counter: its own for a stage in this process, else as last reported (−1: none yet)."""
        if stage in self.stages:
            stats = self.stages[stage].stats
            return {"received": stats.received, "processed": stats.processed,
                    "dropped": stats.frames_dropped}[key]
        return self._reported(stage, key)

    def _topic_counts(self) -> tuple[dict[tuple[str, str], int], dict[tuple[str, str], int]]:
        """(received, published): (stage, topic) → the stage's ``received on`` / ``published on`` count."""
        received, published = {}, {}
        for stage in self.names_in_graph:
            if stage in self.stages:  # its own counts, now
                got, sent = self.stages[stage].topic_counts()
                received.update({(stage, t): n for t, n in got.items()})
                published.update({(stage, t): n for t, n in sent.items()})
                continue
            for key, value in self._values(stage).items():
                for prefix, counts in (("received on ", received), ("published on ", published)):
                    if key.startswith(prefix) and value.isdigit():
                        counts[(stage, key[len(prefix):])] = int(value)
        return received, published

    def _unreceived(self, stages: list[str], upstream: list[str], counts=None) -> dict[tuple[str, str], int]:
        """(stage, topic) → messages the ``upstream`` stages before it in the graph published on
        the topic that the stage has not received (yet), for every input topic of each of ``stages``; ``counts``:
        ``_topic_counts()`` if the caller has them."""
        received, published = counts or self._topic_counts()
        order = {name: i for i, name in enumerate(self.names_in_graph)}
        out = {}
        for (stage, topic), got in received.items():
            if stage in stages:
                # A stage's feedback from a later one (the detector's object/pose) stops first: not lost.
                sent = sum(n for (s, t), n in published.items() if t == topic and s in upstream
                           and order[s] < order[stage])
                out[(stage, topic)] = max(0, sent - got)
        return out

    def _wait_passed_on(self, this: str, upstream: list[str], quiet: float = 3.0) -> None:
        """Until stage ``this`` has received on each input all that the ``upstream`` stages (already
        finished) published there, or nothing more reached it for ``quiet`` seconds (the rest was
        lost: its /diagnostics and the summary count it)."""
        last = [None, time.monotonic()]

        def passed_on() -> bool:
            counts = self._topic_counts()
            if counts[0] != last[0]:
                last[:] = [counts[0], time.monotonic()]
            return not any(self._unreceived([this], upstream, counts).values()) or time.monotonic() - last[1] > quiet

        self.spin_until(passed_on, self.drain_timeout, stoppable=False)

    def finish(self) -> None:
        """Every stage publishes what it holds, in pipeline order so that its last outputs reach
        the next stage while that one still runs; wait until it is all recorded."""
        rec = self.recorder
        for i, (name, child) in enumerate(zip(self.names_in_graph, self.children)):
            self._check_children()
            if name in self.dead:
                continue
            if i > 0:
                self._wait_passed_on(name, self.names_in_graph[:i])
            self.stopping.add(name)
            child.send_signal(signal.SIGINT)
            self.spin_until(lambda c=child: c.poll() is not None, 30.0, stoppable=False)
        # In this process too, a stage finishes once the one before it has passed on all it held.
        local = [name for name in self.names_in_graph if name in self.stages]
        for i, name in enumerate(local):
            t0 = time.perf_counter()
            if i > 0:
                self._wait_passed_on(name, local[:i])
            t1 = time.perf_counter()
            self.stages[name].finish()
            if time.perf_counter() - t0 > 1.0:
                self.log(f"stopping: {name} got its last inputs in {t1 - t0:.1f} s and flushed in "
                         f"{time.perf_counter() - t1:.1f} s")
        t_finish = time.perf_counter()

        def flushed() -> bool:
            if self.bag is not None and self.bag.per_topic.get(rec.resolve_topic_name(rec.TOPIC), 0) \
                    < rec.count:
                return False  # the bag has not written what the results have
            if not self.live and rec.count >= len(self.sent):
                return True
            if self.stages:  # in this process the final stage's own count says how many bodies are on their way
                return rec.count >= self.stages[self.final].stats.processed
            last = max([t_finish, *rec.arrival.values()])
            return all(c.poll() is not None for c in self.children) and time.perf_counter() - last > 2.0

        self.spin_until(flushed, self.drain_timeout, stoppable=False)
        if self.object_stage is not None:  # its poses come after the bodies
            self.spin_until(lambda: len(rec.objects) >= self._count(self.object_stage, "processed"),
                            self.drain_timeout, stoppable=False)
        for child in self.children:
            try:
                child.wait(timeout=30)
            except subprocess.TimeoutExpired:
                child.kill()
        # The summary shows each stage's last /diagnostics: have one sent after the last output
        # (a stage in its own process sent it on the way out), and wait until it is the one
        # recorded: an earlier report still queued would otherwise arrive after the wait began.
        for node in self.stages.values():
            node.publish_diagnostics()
        self.spin_until(lambda: all(self._reported(n, key) == self._count(n, key)
                                    for n in self.stages for key in ("received", "processed")),
                        2.0, stoppable=False)

    def summarise(self) -> RunSummary:
        """The summary, and the results (--out) and the bag (--record) written."""
        s, rec = self.summary, self.recorder
        sent = self.sent
        if self.live:
            self.names = {stamp: f"t{stamp * 1e-9:08.3f}" for stamp in rec.bodies}
            sent = rec.images  # when the camera's images came, as this process heard them
            s.image_size = s.image_size or rec.image_size
        first = self.names_in_graph[0]
        s.frames_in = len(self.sent) if not self.live else max(self._count(first, "received"), 0)
        s.frames_out = rec.count
        s.stages = {name: dict(self._values(name)) for name in self.names_in_graph}
        s.dropped = {name: max(self._count(name, "dropped"), 0) for name in self.names_in_graph}
        # Every stage has finished: what was published and never received is lost, exactly.
        s.lost = {f"{topic} → {stage}": n for (stage, topic), n in
                  self._unreceived(self.names_in_graph, self.names_in_graph).items()}
        s.dead = list(self.dead)
        arrivals = [rec.arrival[stamp] for stamp in rec.bodies]
        if sent and arrivals:
            # An endless stream keeps only its latest frames' times: the first image starts the clock.
            start = rec.first_image if self.live and rec.first_image else min(sent.values())
            s.seconds = max(arrivals) - start
            s.fps = s.frames_out / s.seconds if s.seconds > 0 else 0.0
            span = max(arrivals) - min(arrivals)
            s.output_fps = (len(arrivals) - 1) / span if span > 0 else 0.0
            lat = 1000 * np.array([rec.arrival[t] - sent[t] for t in sorted(rec.bodies) if t in sent])
            if len(lat):
                q = max(1, len(lat) // 4)
                s.latency_ms = {"p50": float(np.percentile(lat, 50)), "p90": float(np.percentile(lat, 90)),
                                "max": float(lat.max()), "p50_first_quarter": float(np.median(lat[:q])),
                                "p50_last_quarter": float(np.median(lat[-q:]))}
        if self.out is not None:
            from vistracker_ros.results import save_results

            seq = self.seq
            body_model = self.params[self.final]["body_model"]
            results = rec.results(self.names, body_model, seq.object_category if seq else None,
                                  seq.fps if seq else None)
            self.log(f"results → {save_results(results, self.out)}")
        if self.bag is not None:
            self.bag.close()
            self.log(f"recorded {self.bag.count} messages → {self.record}")
        return s

    def close(self) -> None:
        import rclpy

        for node in self._nodes():
            node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
