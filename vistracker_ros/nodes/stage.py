"""What every vistracker node shares: declared parameters, /diagnostics, bad-input reporting,
the accounting of its topics, and the worker that runs its method stage (``runtime.StageRunner``).

Accounting: a node counts every message it publishes (``published on TOPIC``) and receives
(``received on TOPIC``) and reports both on /diagnostics; it listens to the other nodes'
reports, so for each input another vistracker node publishes it reports ``lost on TOPIC``,
the messages its upstream had published by a report at least ``loss_grace`` seconds old that
have not arrived, and ``upstream silent`` when such a node has not reported for
``silent_after`` seconds (it died, or its process hangs).
"""
from __future__ import annotations

import time
from collections import deque
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from vistracker_ros.errors import InputError, VistrackerError
from vistracker_ros.runtime import AFTER_STOP, StageRunner, StageStats

__all__ = ["RELIABLE", "ParameterError", "StageNode"]

# What the graph's own listeners (recorders, tests) subscribe with: every output, in order, with
# room for a burst (a prefit window, published at once).
RELIABLE = QoSProfile(depth=300, reliability=ReliabilityPolicy.RELIABLE)


class ParameterError(VistrackerError, ValueError):
    """A node parameter of the wrong type; the text names the node and the parameter."""


class _CountedPublisher:
    """A publisher that counts what it sent (for ``published on TOPIC``)."""

    def __init__(self, publisher) -> None:
        self.publisher, self.count = publisher, 0

    def publish(self, msg) -> None:
        self.publisher.publish(msg)
        self.count += 1

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()


class StageNode(Node):
    """A node for one pipeline stage. Subclasses declare their parameters through ``param``,
    their topics through ``subscribe`` and ``advertise``.

    ``CAMERA_INPUT``: the node's inputs come from a camera (the ingest node), where dropping a
    late frame is right: best-effort by default. Every other node's inputs are a stage's
    outputs, which must all arrive: reliable, deep enough for a window published at once.
    """

    CAMERA_INPUT = False

    def __init__(self, name: str, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.stats = StageStats(name)
        self.diagnostics_period = self.param("diagnostics_period", 1.0, "seconds between /diagnostics reports")
        camera = self.CAMERA_INPUT
        reliable = self.param("reliable_input", not camera,
                              "reliable input QoS (false: best effort, which also takes best-effort publishers)")
        depth = self.param("input_depth", 10 if camera else 300, "input queue depth (messages per topic)")
        self.input_qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE if reliable
                                    else ReliabilityPolicy.BEST_EFFORT)
        # Reliable outputs with room for a whole window published at once (a prefit flush).
        self.output_qos = QoSProfile(depth=self.param("output_depth", 300, "output queue depth"),
                                     reliability=ReliabilityPolicy.RELIABLE)
        self.loss_grace = self.param("loss_grace", 2.0, "seconds a message may take from an upstream report "
                                                        "to arrival before it counts as lost")
        self.silent_after = self.param("silent_after", 5.0, "seconds without a report from an upstream node "
                                                            "before it counts as silent")
        # Topics that must be linked before frames can flow (see connected()).
        self.required_inputs: list[str] = []
        self.required_outputs: list[str] = []
        self.runner: StageRunner | None = None
        self.sync = None  # a node's synchroniser (runtime.ApproximateSync), flushed by finish()
        self.accepting = True  # False once finish() began: what comes then is dropped as AFTER_STOP
        self._reported_errors = 0
        self._received_on: dict[str, int] = {}
        self._published_on: dict[str, _CountedPublisher] = {}
        # input topic → upstream node → recent (heard at, published count) reports
        self._upstream: dict[str, dict[str, deque]] = {}
        self._upstream_heard: dict[str, float] = {}
        self._baseline: dict[tuple[str, str], tuple[int, int]] = {}  # (topic, node) → (its count, received) then
        # Diagnostics go to the absolute topic: one aggregator for the whole graph.
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.create_timer(self.diagnostics_period, self.publish_diagnostics)
        self.torch_threads()

    def subscribe(self, msg_type, topic: str, callback, frames: bool = False) -> None:
        """An input: each message is counted on its topic (and as a ``received`` frame for the
        one input per frame that ``frames`` marks); once the node stopped, it is not handed to
        ``callback``, and a frame's input counts as a frame dropped (``arrived after stop``). The
        other inputs (a fed-back pose, camera_info) are counted on their topic only: the frames
        they belong to are counted on their own inputs."""
        from vistracker_ros.nodes.messages import stamp_ns

        name = self.resolve_topic_name(topic)
        self._received_on[name] = 0

        def on_message(msg) -> None:
            self._received_on[name] += 1
            self.stats.received += frames
            if not self.accepting:
                if frames:
                    self.stats.drop(AFTER_STOP, stamp_ns(msg.header))
                return
            callback(msg)

        self.create_subscription(msg_type, topic, on_message, self.input_qos)

    def advertise(self, msg_type, topic: str) -> _CountedPublisher:
        """An output, reliable, counted on its topic."""
        pub = _CountedPublisher(self.create_publisher(msg_type, topic, self.output_qos))
        self._published_on[self.resolve_topic_name(topic)] = pub
        return pub

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now, me = self.now_s(), self.get_fully_qualified_name()
        for status in msg.status:
            if status.hardware_id == me:
                continue
            for kv in status.values:
                topic = kv.key[len("published on "):] if kv.key.startswith("published on ") else None
                if topic in self._received_on and kv.value.isdigit():
                    count, by_node = int(kv.value), self._upstream.setdefault(topic, {})
                    reports = by_node.get(status.hardware_id)
                    if reports is None or count < reports[-1][1]:
                        # First heard, or the upstream restarted (counts from 0): what it published
                        # before is counted from here, against what this node has received by now.
                        # First heard, no more than the report's count: messages published after the
                        # report can arrive before it (another topic), and are not owed by it.
                        received = self._received_on[topic]
                        if reports is None:
                            received = min(received, count)
                        reports = by_node[status.hardware_id] = deque(maxlen=32)
                        self._baseline[(topic, status.hardware_id)] = (count, received)
                    reports.append((now, count))
                    self._upstream_heard[status.hardware_id] = now

    def losses(self) -> dict[str, int]:
        """Per input topic with an upstream vistracker node: messages it published by a report at
        least ``loss_grace`` seconds old, less the messages received on the topic (≥ 0), both
        counted from the first report heard (a node that starts late or restarts is not
        charged with what came before it)."""
        cutoff, out = self.now_s() - self.loss_grace, {}
        for topic, by_node in self._upstream.items():
            sent, received = 0, None
            for node, reports in by_node.items():
                count = next((n for t, n in reversed(reports) if t <= cutoff), None)
                if count is not None:
                    pub0, recv0 = self._baseline[(topic, node)]
                    sent += count - pub0
                    received = max(received or 0, self._received_on[topic] - recv0)
            if received is not None:
                out[topic] = max(0, sent - received)
        return out

    def silent_upstream(self) -> list[str]:
        """Upstream vistracker nodes that have not reported for ``silent_after`` seconds."""
        now = self.now_s()
        return sorted(node for node, t in self._upstream_heard.items() if now - t > self.silent_after)

    def param(self, name: str, default: Any, description: str) -> Any:
        """Declares a parameter; an integer given for a float one is taken as that float."""
        value = self.declare_parameter(name, default, ParameterDescriptor(description=description,
                                                                          dynamic_typing=True)).value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not type(default):
            raise ParameterError(f"node {self.get_name()}: parameter {name} = {value!r} is not a "
                                 f"{type(default).__name__} ({description})")
        return value

    def camera_topics(self, names: tuple[str, ...]) -> dict[str, str]:
        """The ``image`` topic parameter and one per name in ``names``, whose empty default is the
        image topic's sibling of that name (``camera/person_mask`` next to ``camera/image_raw``)."""
        import posixpath

        image = self.param("image", "camera/image_raw", "the colour image topic")
        folder = posixpath.dirname(image)
        topics = {"image": image}
        for name in names:
            given = self.param(name, "", f"the {name.replace('_', ' ')} topic (empty: next to the image)")
            topics[name] = given or (posixpath.join(folder, name) if folder else name)
        return topics

    def window_parameters(self, window: int, stride: int, iterations: int,
                          max_update_seconds: float) -> tuple[int, int, int, float]:
        """(window, stride, iterations, max_update_seconds) of a stage fitted over sliding windows
        (the prefit, the joint optimisation), declared with these defaults."""
        window = self.param("window", window, "frames per window of the fit")
        stride = self.param("stride", stride, "new frames per window update")
        iterations = self.param("iterations", iterations, "loss evaluations (L-BFGS) per window update")
        seconds = self.param("max_update_seconds", max_update_seconds,
                             "stop an update's fit at this time (0: its evaluations alone bound it)")
        if seconds < 0:
            raise ParameterError(f"node {self.get_name()}: parameter max_update_seconds = {seconds} is negative "
                                 "(0 turns the bound off)")
        return window, stride, iterations, seconds

    def torch_threads(self) -> None:
        """The ``threads`` parameter: torch's threads in this process (0: torch's default, one per
        core). One by default: the graph's stages run side by side, and on two cores two
        threads each spent their time waiting for each other (docs/benchmarks.md, "Runtime
        throughput")."""
        threads = self.param("threads", 1, "torch threads (1: the stages share the cores; 0: torch's default)")
        if threads > 0:
            import torch

            torch.set_num_threads(threads)

    def body_model_choice(self) -> tuple[str, str | None]:
        """(name, model file) of the configured body model: ``body.model`` / ``body.model_path`` of
        the configuration, which the graph passes as these two parameters."""
        name = self.param("body_model", "anny", "body model: anny or smpl (config: body.model)")
        path = self.param("body_model_path", "", "the SMPL model file for body_model smpl (config: body.model_path)")
        if name not in ("anny", "smpl"):
            raise ParameterError(f"node {self.get_name()}: parameter body_model = {name!r}: use anny or smpl")
        return name, path or None

    def run_stage(self, make_stage, emit, *, flush_after: float, max_queue: int = 256,
                  policy: str = "drop_oldest") -> StageRunner:
        """Runs the node's ``OnlineStage`` on a worker behind a bounded queue; ``emit(stamp, frame_id,
        output)`` publishes. The first stage is made here, so that the stage's own checks of its
        settings fail the node at start, naming it. A stage that raises later is reported as
        ERROR on /diagnostics and in the log, loses the frames it held (counted as "stage
        error") and starts afresh."""
        try:
            first = make_stage()
        except ValueError as exc:
            raise ParameterError(f"node {self.get_name()}: {exc}") from exc
        try:
            self.runner = StageRunner(make_stage, emit, self.stats, max_queue, policy, flush_after,
                                      on_error=lambda text: self.get_logger().error(f"stage failed: {text}"),
                                      name=self.get_name(), stage=first)
        except ValueError as exc:  # the queue's own checks
            raise ParameterError(f"node {self.get_name()}: parameter max_queue = {max_queue} / drop_policy = "
                                 f"{policy!r}: {exc}") from exc
        return self.runner

    def queue_depth(self) -> int:
        return self.runner.pending if self.runner is not None else 0

    def finish(self) -> None:
        """End of stream: take no more input, process what is queued and publish what the stage
        still holds; what waits for partners that never came is dropped and counted."""
        self.accepting = False
        if self.sync is not None:
            self.sync.flush()
        if self.runner is not None:
            self.runner.finish()

    def destroy_node(self) -> None:
        if self.runner is not None:
            self.runner.close()
        super().destroy_node()

    def connected(self) -> bool:
        """Whether every required input has a publisher matched to this node's subscription and
        every required output a subscription matched to its publisher (a replay waits for it, or
        loses its first frames). Matched, not merely discovered: the ROS graph lists an endpoint
        as soon as discovery announces it, and a message sent before the two are matched is lost."""
        def matched(topic: str, endpoints, count, in_graph) -> bool:
            name = self.resolve_topic_name(topic)
            mine = [e for e in endpoints if e.topic_name == name]
            return any(count(e) > 0 for e in mine) if mine else in_graph(name) > 0

        return (all(matched(t, self.subscriptions, lambda s: s.get_publisher_count(), self.count_publishers)
                    for t in self.required_inputs)
                and all(matched(t, self.publishers, lambda p: p.get_subscription_count(), self.count_subscribers)
                        for t in self.required_outputs))

    def reject(self, topic: str, stamp_ns: int | None, reason: str | InputError, detail: str = "") -> None:
        """A bad or unusable input: counted under ``reason`` (one of a fixed set; an InputError
        brings its own), logged with the detail (the first ten of a reason, then one in a
        hundred), and the node goes on. A bad message of a
        synchronised frame drops its partners at once (``sync.discard``)."""
        if isinstance(reason, InputError):
            reason, detail = reason.reason, str(reason)
            if self.sync is not None and stamp_ns is not None:
                self.sync.discard(stamp_ns)
        self.stats.drop(reason, stamp_ns)
        n = self.stats.dropped[reason]
        if _logged(n):
            when = "" if stamp_ns is None else f" at stamp {stamp_ns * 1e-9:.6f}"
            so_far = "" if n <= 10 else f"; {n} for this reason so far, 1 in 100 logged"
            self.get_logger().warning(f"dropped a message on {self.resolve_topic_name(topic)}{when}: {reason}"
                                      + (f" ({detail})" if detail else "") + so_far)

    def note(self, reason: str, stamp_ns: int, where: str) -> None:
        """A frame that goes out with less than a full output: counted under ``reason`` (one of
        a fixed set, on /diagnostics) and logged, sampled as ``reject`` samples drops."""
        n = self.stats.note(reason)
        if _logged(n):
            so_far = "" if n <= 10 else f"; {n} for this reason so far, 1 in 100 logged"
            self.get_logger().warning(f"frame at stamp {stamp_ns * 1e-9:.6f} on {self.resolve_topic_name(where)}: "
                                      f"{reason}{so_far}")

    def publish_diagnostics(self) -> None:
        new_drops = self.stats.new_drops()
        level = DiagnosticStatus.WARN if new_drops else DiagnosticStatus.OK
        problems = [f"{new_drops} frames dropped since the last report"] if new_drops else []
        losses, silent = self.losses(), self.silent_upstream()
        problems += [f"{n} messages lost on {topic}" for topic, n in losses.items() if n]
        if silent:
            problems.append(f"no report from {', '.join(silent)} for {self.silent_after:.0f} s")
        if problems:
            level = DiagnosticStatus.WARN
        message = "; ".join(problems) or "ok"
        errors = self.runner.errors if self.runner is not None else 0
        if errors > self._reported_errors:  # ERROR until a report with no new failure
            level, message = DiagnosticStatus.ERROR, f"stage failed ({errors} in all): {self.runner.last_error}"
        self._reported_errors = errors
        values = [KeyValue(key=k, value=v) for k, v in self.diagnostic_values(losses, silent).items()]
        status = DiagnosticStatus(level=level, name=f"vistracker/{self.get_name()}", message=message,
                                  hardware_id=self.get_fully_qualified_name(), values=values)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def topic_counts(self) -> tuple[dict[str, int], dict[str, int]]:
        """(received, published) messages per topic, by full topic name."""
        return dict(self._received_on), {t: p.count for t, p in self._published_on.items()}

    def diagnostic_values(self, losses: dict[str, int] | None = None, silent: list[str] | None = None) -> dict[str, str]:
        """What /diagnostics reports (``vistracker run`` reads the same of a stage in its process)."""
        values = self.stats.values(self.queue_depth())
        values["connected"] = str(self.connected()).lower()
        values["errors"] = str(self.runner.errors if self.runner is not None else 0)
        values.update({f"received on {t}": str(n) for t, n in self._received_on.items()})
        values.update({f"published on {t}": str(p.count) for t, p in self._published_on.items()})
        values.update({f"lost on {t}": str(n) for t, n in (self.losses() if losses is None else losses).items()})
        values["upstream silent"] = ", ".join(self.silent_upstream() if silent is None else silent)
        return values

    @staticmethod
    def now_s() -> float:
        return time.perf_counter()


def _logged(n: int) -> bool:
    """Whether the n-th occurrence of a reason is logged: the first ten, then one in a hundred
    (an overloaded stream drops many a second: the log keeps a sample)."""
    return n <= 10 or n % 100 == 0
