"""The stage contract's worker: outputs in order with their stamps, drops counted by reason,
and a stage that raises is reported and started afresh while the worker goes on."""
from __future__ import annotations

import threading
import time

from vistracker_ros.runtime import AFTER_STOP, Dropped, StageRunner, StageStats


class _Lagged:
    """An OnlineStage that returns each frame ``lag`` frames later, doubled; a frame whose
    input is negative yields Dropped; an input of 99 raises."""

    def __init__(self, lag: int = 2) -> None:
        self.lag, self.held = lag, []

    @property
    def pending(self) -> int:
        return len(self.held)

    def push(self, stamp_ns, x):
        if x == 99:
            raise RuntimeError("bad frame 99")
        self.held.append((stamp_ns, Dropped("negative") if x < 0 else 2 * x))
        return [self.held.pop(0)] if len(self.held) > self.lag else []

    def flush(self):
        out, self.held = self.held, []
        return out


def _wait(condition, timeout=5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not condition():
        time.sleep(0.005)
    return condition()


def _runner(**kwargs):
    emitted, errors = [], []
    stats = StageStats("test")
    runner = StageRunner(_Lagged, lambda stamp, meta, out: emitted.append((stamp, meta, out)), stats,
                         on_error=errors.append, **kwargs)
    return runner, stats, emitted, errors


def test_outputs_come_in_order_with_their_stamps_and_meta_and_drops_are_counted():
    runner, stats, emitted, _ = _runner(flush_after=0)
    for i, x in enumerate([1, 2, -1, 3, 4]):
        runner.submit(100 + i, f"cam{i}", x)
    assert _wait(lambda: len(emitted) == 2)  # the first three are out, one of them dropped
    assert runner.pending == 2
    runner.finish()
    assert emitted == [(100, "cam0", 2), (101, "cam1", 4), (103, "cam3", 6), (104, "cam4", 8)]
    assert stats.processed == 4 and dict(stats.dropped) == {"negative": 1} and runner.pending == 0
    assert len(stats.latencies) == 4


def test_a_stage_that_raises_is_reported_loses_what_it_held_and_the_worker_goes_on():
    runner, stats, emitted, errors = _runner(flush_after=0)
    for i, x in enumerate([1, 2, 99, 5, 6, 7, 8]):
        runner.submit(i, None, x)
    runner.finish()
    # Frames 0 and 1 were held by the stage that failed on frame 2: lost with it, and counted.
    assert runner.errors == 1 and "RuntimeError: bad frame 99" in runner.last_error
    assert len(errors) == 1 and "Traceback" in errors[0]
    assert dict(stats.dropped) == {"stage error": 3}
    assert [stamp for stamp, _, _ in emitted] == [3, 4, 5, 6] and stats.processed == 4


def test_a_full_queue_drops_by_policy_and_counts_it():
    release = threading.Event()

    class _Blocked(_Lagged):
        def push(self, stamp_ns, x):
            release.wait()
            return super().push(stamp_ns, x)

    stats = StageStats("test")
    runner = StageRunner(_Blocked, lambda *_: None, stats, max_queue=2, policy="drop_newest", flush_after=0)
    runner.submit(0, None, 0)
    assert _wait(lambda: not len(runner.queue))  # the worker holds frame 0, blocked
    for i in range(1, 6):
        runner.submit(i, None, i)
    assert dict(stats.dropped) == {"queue full (drop_newest)": 3} and runner.pending == 3
    release.set()
    runner.finish()
    assert stats.frames_dropped == 3 and runner.pending == 0


def test_frames_after_finish_are_dropped_as_arrived_after_stop():
    runner, stats, emitted, _ = _runner(flush_after=0)
    for i in range(4):
        runner.submit(i, None, i)
    runner.finish()
    for i in range(4, 7):
        runner.submit(i, None, i)
    assert [stamp for stamp, _, _ in emitted] == [0, 1, 2, 3]
    assert dict(stats.dropped) == {AFTER_STOP: 3} and stats.frames_dropped == 3 and runner.pending == 0


def test_drops_count_once_per_frame_and_once_per_message():
    stats = StageStats("test")
    for reason, stamp in (("bad keypoints", 10), ("partner rejected", 10), ("partner rejected", 10),
                          ("bad image", 20), ("queue full", None)):
        stats.drop(reason, stamp)
    values = stats.values()
    assert values["dropped"] == "3" and values["dropped messages"] == "5"
    assert values["dropped: partner rejected"] == "2" and stats.new_drops() == 3 and stats.new_drops() == 0


def test_a_paused_stream_is_flushed_after_flush_after_seconds():
    runner, stats, emitted, _ = _runner(flush_after=0.1)
    for i in range(3):
        runner.submit(i, None, 1)
    assert _wait(lambda: len(emitted) == 3, timeout=3.0)
    runner.close()
    assert runner.pending == 0


def test_an_idle_worker_sleeps_until_a_frame_comes():
    runner, stats, emitted, _ = _runner(flush_after=0)
    polls = []
    get = runner.queue.get
    runner.queue.get = lambda: polls.append(1) or get()
    time.sleep(0.3)
    assert len(polls) <= 2, len(polls)        # a worker polling every 5 ms would look 60 times
    for i in range(3):
        runner.submit(i, None, 1)
    assert _wait(lambda: len(emitted) == 1)   # woken by the frames (the stage holds two)
    runner.close()


def test_the_stages_own_compute_time_is_reported_per_frame():
    class Slow(_Lagged):
        def push(self, stamp_ns, x):
            time.sleep(0.02)
            return super().push(stamp_ns, x)

    stats = StageStats("slow")
    runner = StageRunner(Slow, lambda *_: None, stats, flush_after=0)
    for i in range(5):
        runner.submit(i, None, i)
    runner.finish()
    per_frame = float(stats.values()["compute per frame (ms)"])
    assert 20.0 <= per_frame < 40.0, per_frame   # 5 pushes of 20 ms over 5 frames
