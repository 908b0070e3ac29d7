"""Per-stage counters for /diagnostics: frames received, processed and dropped (by reason), latency."""
from __future__ import annotations

from collections import Counter, deque

import numpy as np

__all__ = ["StageStats"]


class StageStats:
    """What one stage has done. Latencies are seconds from a frame's arrival to its output."""

    def __init__(self, name: str, latency_window: int = 1000) -> None:
        self.name = name
        self.received = 0
        self.processed = 0
        self.dropped: Counter[str] = Counter()
        self.noted: Counter[str] = Counter()   # frames that came out with less than a full output, by reason
        self.latencies = deque(maxlen=latency_window)
        self._reported_drops = 0

    def drop(self, reason: str, count: int = 1) -> None:
        self.dropped[reason] += count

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
        """Drops since the previous call (for a status level that recovers)."""
        total = sum(self.dropped.values())
        new, self._reported_drops = total - self._reported_drops, total
        return new

    def values(self, queue_depth: int = 0) -> dict[str, str]:
        out = {"received": str(self.received), "processed": str(self.processed),
               "dropped": str(sum(self.dropped.values())), "queue depth": str(queue_depth)}
        out.update({f"latency {k} (ms)": f"{v:.2f}" for k, v in self.latency_percentiles().items()})
        out.update({f"dropped: {reason}": str(n) for reason, n in sorted(self.dropped.items())})
        out.update({f"noted: {reason}": str(n) for reason, n in sorted(self.noted.items())})
        return out
