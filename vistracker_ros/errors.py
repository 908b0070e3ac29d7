"""The project's errors: each names what was wrong (which file, frame, topic or parameter).

Every error a user can cause with their input derives from ``VistrackerError`` (and from
``ValueError``, where the input was a bad value), so the CLI turns each into one line and
exit code 2; anything else is a bug and keeps its traceback.
"""
from __future__ import annotations

__all__ = ["HvopError", "InputError", "PrefitError", "SmoothNetError", "TrainingError", "VistrackerError"]


class VistrackerError(Exception):
    """Base of every error a user's input, files or parameters can cause."""


class InputError(VistrackerError, ValueError):
    """A bad input message or frame. ``reason`` is one of a fixed set of short phrases (a node
    counts drops by it on /diagnostics); the text gives the details (for the log)."""

    def __init__(self, detail: str, reason: str) -> None:
        super().__init__(detail)
        self.reason = reason


class PrefitError(VistrackerError, ValueError):
    """SMPL-T prefit: keypoints of the wrong shape or layout, window settings out of range, an unknown method."""


class HvopError(VistrackerError, ValueError):
    """HVOP-Net: clip, lag or stride settings out of range, sequences without object poses."""


class SmoothNetError(VistrackerError, ValueError):
    """SmoothNet: weights or inputs that do not fit its window or channels."""


class TrainingError(VistrackerError, ValueError):
    """A training run: a stale or foreign checkpoint, an empty or unusable split."""
