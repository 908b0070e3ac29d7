"""What every training loop here shares: seeding, resumable checkpoints and progress lines.

A run is reproducible from its seed: the data sampler draws from one numpy Generator and
torch from one seed, and a checkpoint stores both states, so a resumed run continues
exactly where it stopped.
"""
from __future__ import annotations

import hashlib
import pickle
import sys
import time
from pathlib import Path

import numpy as np
import torch

from vistracker_ros.errors import TrainingError

__all__ = ["TrainState", "data_fingerprint", "save_checkpoint", "load_checkpoint", "Progress"]


class TrainState:
    """step, best validation score, and the random states of a training run."""

    def __init__(self, seed: int) -> None:
        self.step = 0
        self.best = float("inf")
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)


def data_fingerprint(arrays) -> str:
    """A hash of the training arrays, kept in a checkpoint's config so that a run on other
    data (a regenerated split) does not resume from it."""
    digest = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a)
        digest.update(str((a.dtype, a.shape)).encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def save_checkpoint(path: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, state: TrainState,
                    config: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "step": state.step,
                "best": state.best, "rng": pickle.dumps(state.rng.bit_generator.state),
                "torch_rng": torch.get_rng_state(), "config": config}, tmp)
    tmp.replace(path)


def load_checkpoint(path: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, state: TrainState,
                    config: dict) -> bool:
    """Resume from ``path`` when it exists and was written with the same config; True if resumed."""
    if not path.is_file():
        return False
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if ckpt["config"].get("data") != config.get("data"):
        raise TrainingError(f"checkpoint {path} was written for other training data; delete it to start afresh")
    if ckpt["config"] != config:
        raise TrainingError(f"checkpoint {path} was written with another configuration; delete it to start afresh")
    model.load_state_dict(ckpt["model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    state.step, state.best = ckpt["step"], ckpt["best"]
    state.rng.bit_generator.state = pickle.loads(ckpt["rng"])
    torch.set_rng_state(ckpt["torch_rng"])
    return True


class Progress:
    """One line per report: step/total, rate and the given metrics."""

    def __init__(self, total: int, what: str, start_step: int = 0) -> None:
        self.total, self.what, self.start_step, self.t0 = total, what, start_step, time.time()

    def report(self, step: int, **metrics: float) -> None:
        done = step - self.start_step
        rate = done / max(time.time() - self.t0, 1e-9)
        eta = (self.total - step) / rate if rate > 0 else float("nan")
        vals = "  ".join(f"{k} {v:.4g}" for k, v in metrics.items())
        print(f"[{self.what}] {step}/{self.total}  {rate:.1f} it/s  eta {eta / 60:.1f} min  {vals}", flush=True,
              file=sys.stdout)


def save_network(net: torch.nn.Module, path: str | Path, **meta) -> None:
    """Write a network that keeps its constructor arguments in ``net.config``, with ``meta``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"config": net.config, "state_dict": net.state_dict(), "meta": meta}, path)


def load_network(cls, path: str | Path, train_command: str):
    """The network of class ``cls`` written by ``save_network``, in eval mode."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{cls.__name__} weights {path} do not exist (train them with `{train_command}`)")
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    net = cls(**ckpt["config"])
    net.load_state_dict(ckpt["state_dict"])
    return net.eval()
