"""Resumable training: a checkpoint resumes its own run and refuses one on other data."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vistracker_ros.hvop.sequences import PoseSequence
from vistracker_ros.smoothnet.train import SmoothNetTrainConfig, train_object_smoothnet


def _sequences(seed: int, n: int = 2, frames: int = 100) -> list[PoseSequence]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        rot = Rotation.from_rotvec(np.outer(np.linspace(0, 1, frames), rng.normal(size=3))).as_matrix()
        out.append(PoseSequence(f"s{i}", "boxsmall", np.tile(np.eye(3, dtype=np.float32), (frames, 20, 1, 1)),
                                np.zeros((frames, 3), np.float32), rot, np.zeros((frames, 3)),
                                rng.uniform(0, 1, frames).astype(np.float32), np.arange(frames) * 33_000_000))
    return out


def test_a_checkpoint_of_other_data_is_refused(tmp_path):
    ckpt = tmp_path / "run.ckpt"
    cfg = SmoothNetTrainConfig(iterations=2, batch=2)
    train_object_smoothnet(_sequences(0), tmp_path / "w.pt", cfg, checkpoint=ckpt)
    train_object_smoothnet(_sequences(0), tmp_path / "w.pt", cfg, checkpoint=ckpt)  # resumes: nothing to do
    with pytest.raises(ValueError, match="other training data"):
        train_object_smoothnet(_sequences(1), tmp_path / "w.pt", cfg, checkpoint=ckpt)
