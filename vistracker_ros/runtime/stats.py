"""Per-stage counters for /diagnostics: frames received, processed and dropped (by reason), latency."""
from __future__ import annotations

from collections import Counter, OrderedDict, deque

import numpy as np

__all__ = ["StageStats"]


class StageStats:
    """What one stage has done. Latencies are seconds from a frame's arrival to its output.

    Drops are counted per message, by reason (``dropped``), and per frame (``frames_dropped``):
    the messages of one frame (an image and its masks, say) share a stamp, so a frame whose
    keypoints were bad and whose image then found no partner counts once.
    """

    RECENT = 4096  # stamps remembered to count a frame's drops once (a frame's parts come within seconds)

    def __init__(self, name: str, latency_window: int = 1000) -> None:
        self.name = name
        self.received = 0
        self.processed = 0
        self.dropped: Counter[str] = Counter()
        self.frames_dropped = 0
        self.noted: Counter[str] = Counter()   # frames that came out with less than a full output, by reason
        self.latencies = deque(maxlen=latency_window)
        self.busy_seconds = 0.0   # in the stage's own computation (its pushes and flushes)
        self._reported_drops = 0
        self._dropped_stamps: OrderedDict[int, None] = OrderedDict()

    def drop(self, reason: str, stamp_ns: int | None = None) -> None:
        """One message (of the frame at ``stamp_ns``; None: a frame of its own) dropped for ``reason``,
        one of the stage's fixed reasons."""
        self.dropped[reason] += 1
        if stamp_ns is None:
            self.frames_dropped += 1
        elif stamp_ns not in self._dropped_stamps:
            self.frames_dropped += 1
            self._dropped_stamps[stamp_ns] = None
            if len(self._dropped_stamps) > self.RECENT:
                self._dropped_stamps.popitem(last=False)

    def note(self, reason: str) -> int:
        """Count a frame that came out incomplete (say, visibility 0 and no pose); returns its count so far."""
        self.noted[reason] += 1
        return self.noted[reason]

    def latency_percentiles(self) -> dict[str, float]:
        """p50/p90/p99/max of the recent latencies, milliseconds (NaN before any output)."""
        if not self.latencies:
            return {k: float("nan") for k in ("p50", "p90", "p99", "max")}
        ms = 1000.0 * np.asarray(self.latencies)
        return {"p50": float(np.percentile(ms, 50)), "p90": float(np.percentile(ms, 90)),
                "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}

    def new_drops(self) -> int:
        """Frames dropped since the previous call (for a status level that recovers)."""
        new, self._reported_drops = self.frames_dropped - self._reported_drops, self.frames_dropped
        return new

    def values(self, queue_depth: int = 0) -> dict[str, str]:
        """The /diagnostics values: ``dropped`` counts frames, ``dropped messages`` and each
        ``dropped: REASON`` count messages."""
        out = {"received": str(self.received), "processed": str(self.processed),
               "dropped": str(self.frames_dropped), "dropped messages": str(sum(self.dropped.values())),
               "queue depth": str(queue_depth)}
        out.update({f"latency {k} (ms)": f"{v:.2f}" for k, v in self.latency_percentiles().items()})
        if self.processed and self.busy_seconds:   # stages on a worker (runtime.StageRunner)
            out["compute per frame (ms)"] = f"{1000 * self.busy_seconds / self.processed:.2f}"
        out.update({f"dropped: {reason}": str(n) for reason, n in sorted(self.dropped.items())})
        out.update({f"noted: {reason}": str(n) for reason, n in sorted(self.noted.items())})
        return out
