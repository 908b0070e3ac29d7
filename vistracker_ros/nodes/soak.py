"""`vistracker bench soak`: a long live stream through the graph, for memory growth and latency drift.

A camera-like publisher plays a sequence's frames in a loop at camera rate, each with a new,
increasing stamp, to ``vistracker run --source topic:...`` (a child process, one process or
one per node). Every ``every`` seconds it samples the resident memory of the run and its
node processes and the latency of the bodies that came back in that interval (from the
image's publication to its body, p50/p90); at the end it stops the run with SIGINT and keeps
its summary (frames in and out, drops and losses per stage). Memory growth and latency drift
are least-squares slopes over the samples after the first (the warm-up).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["rss_mb", "run_soak"]

_PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 2**20


def _children(pid: int) -> list[int]:
    """``pid`` and its descendants (procfs; Linux only, as the graph's process mode)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            parents[int(stat.parent.name)] = int(fields[1])
        except (OSError, IndexError, ValueError):
            continue
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += [c for c, parent in parents.items() if parent == p]
    return out


def rss_mb(pid: int) -> float:
    """Resident memory (MB) of ``pid`` and all its descendants."""
    total = 0.0
    for p in _children(pid):
        try:
            total += int(Path(f"/proc/{p}/statm").read_text().split()[1]) * _PAGE_MB
        except (OSError, IndexError, ValueError):
            continue
    return total


def _slope_per_minute(t_s: list[float], y: list[float]) -> float:
    if len(t_s) < 2:
        return float("nan")
    return float(np.polyfit(np.asarray(t_s) / 60.0, np.asarray(y), 1)[0])


def run_soak(source: str, minutes: float, fps: float | None = None, frames: int = 60, every: float = 60.0,
             processes: bool = False, settings: list[str] | None = None, log=print) -> dict:
    """Streams ``frames`` frames of the behave:DIR ``source`` in a loop for ``minutes`` at ``fps``
    (default: the sequence's) and returns the samples, the slopes and the run's summary."""
    import rclpy
    from rclpy.context import Context
    from sensor_msgs.msg import JointState

    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.nodes.graph import GraphError, configure_dds, make_executor
    from vistracker_ros.nodes.messages import stamp_ns
    from vistracker_ros.nodes.sources import SourceNode, sequence_frames
    from vistracker_ros.nodes.stage import RELIABLE

    kind, _, where = source.partition(":")
    if kind != "behave" or not Path(where).is_dir():
        raise GraphError(f"soak source {source!r}: use behave:DIR (a generated or BEHAVE-layout sequence)")
    seq = BehaveSequence(where)
    fps = fps or seq.fps
    clip = list(sequence_frames(seq, frames=frames))
    configure_dds()
    ctx = Context()
    rclpy.init(context=ctx)
    camera = SourceNode(context=ctx, namespace="/soak_camera")
    sent: dict[int, float] = {}
    latencies: list[float] = []
    received = [0]

    def on_body(msg) -> None:
        t = sent.pop(stamp_ns(msg.header), None)
        received[0] += 1
        if t is not None:
            latencies.append(time.perf_counter() - t)

    camera.create_subscription(JointState, "/soak/body/joint_states", on_body, RELIABLE)
    executor = make_executor(ctx)
    executor.add_node(camera)
    summary_file = Path(tempfile.mkdtemp(prefix="vistracker_soak_")) / "summary.json"
    cmd = [sys.executable, "-m", "vistracker_ros.cli.main", "run", "--source", "topic:/soak_camera/camera/image_raw",
           "--namespace", "/soak", "--summary", str(summary_file), *(["--processes"] if processes else [])]
    for s in settings or []:
        cmd += ["--set", s]
    proc = subprocess.Popen(cmd, env=dict(os.environ))
    samples: list[dict] = []
    try:
        end = time.monotonic() + 120.0
        while not camera.subscribed() and time.monotonic() < end and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        if not camera.subscribed():
            raise GraphError("the graph did not subscribe to the soak camera within 120 s")
        t_wait = time.monotonic() + 2.0  # the stages report themselves connected
        while time.monotonic() < t_wait:
            executor.spin_once(timeout_sec=0.05)
        log(f"soak: {len(clip)} frames of {seq.root.name} in a loop at {fps:g} frames/s for {minutes:g} min "
            f"({'one process per node' if processes else 'one process'})")
        t0 = time.perf_counter()
        base_stamp = time.time_ns()
        n, next_sample, last_received = 0, every, 0
        while (elapsed := time.perf_counter() - t0) < minutes * 60.0 and proc.poll() is None:
            due = n / fps
            if elapsed >= due:
                stamp, msgs = clip[n % len(clip)]
                stamp = base_stamp + int(round(due * 1e9))
                for _, _, msg in msgs:
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                camera.publish_frame((stamp, msgs))
                sent[stamp] = time.perf_counter()
                n += 1
                while len(sent) > 10_000:  # frames that never came back
                    sent.pop(next(iter(sent)))
            executor.spin_once(timeout_sec=max(0.0, min(0.005, due + 1 / fps - elapsed)))
            if elapsed >= next_sample:
                lat = 1000 * np.asarray(latencies) if latencies else np.full(1, np.nan)
                row = {"minute": round(elapsed / 60.0, 2), "published": n, "bodies": received[0],
                       "bodies_in_interval": received[0] - last_received, "rss_mb": round(rss_mb(proc.pid), 1),
                       "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p90_ms": float(np.percentile(lat, 90))}
                samples.append(row)
                log(f"[{row['minute']:.1f} min] published {n}, bodies {received[0]} (+{row['bodies_in_interval']}), "
                    f"RSS {row['rss_mb']:.0f} MB, latency p50 {row['latency_p50_ms']:.0f} ms "
                    f"p90 {row['latency_p90_ms']:.0f} ms")
                latencies.clear()
                last_received = received[0]
                next_sample += every
        stop = time.monotonic()
        proc.send_signal(signal.SIGINT)
        while proc.poll() is None and time.monotonic() - stop < 120.0:
            executor.spin_once(timeout_sec=0.05)
        stop_seconds = time.monotonic() - stop
    finally:
        if proc.poll() is None:
            proc.kill()
        camera.destroy_node()
        rclpy.try_shutdown(context=ctx)
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    steady = samples[1:]
    return {
        "source": source, "minutes": minutes, "fps": fps, "frames_in_loop": len(clip), "processes": processes,
        "settings": settings or [], "published": n, "bodies": received[0], "exit_code": proc.returncode,
        "stop_seconds": round(stop_seconds, 1), "samples": samples,
        "rss_first_mb": samples[0]["rss_mb"] if samples else None, "rss_last_mb": samples[-1]["rss_mb"] if samples else None,
        "rss_growth_mb_per_min": _slope_per_minute([r["minute"] * 60 for r in steady], [r["rss_mb"] for r in steady]),
        "latency_drift_ms_per_min": _slope_per_minute([r["minute"] * 60 for r in steady],
                                                      [r["latency_p50_ms"] for r in steady]),
        "summary": summary,
    }
