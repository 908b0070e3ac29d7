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

__all__ = ["Progress", "TrainState", "data_fingerprint", "load_checkpoint", "load_network", "save_checkpoint",
           "save_network", "train_network"]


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
    tmp = path.with_name(path.name + ".tmp")  # per file: DDP ranks write theirs side by side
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


def save_network(net: torch.nn.Module, path: str | Path, frozen: str | None = None, **meta) -> None:
    """Write a network that keeps its constructor arguments in ``net.config``, with ``meta``.
    ``frozen``: the prefix of a submodule that is not trained (weights that come with it, such
    as a pretrained encoder's wheel), left out of the file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v for k, v in net.state_dict().items() if frozen is None or not k.startswith(frozen)}
    torch.save({"config": net.config, "state_dict": state, "meta": meta}, path)


def load_network(cls, path: str | Path, train_command: str, frozen: str | None = None):
    """The network of class ``cls`` written by ``save_network``, in eval mode; the ``frozen``
    submodule keeps the weights its constructor gave it, and everything else must be in the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{cls.__name__} weights {path} do not exist (train them with `{train_command}`)")
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    net = cls(**ckpt["config"])
    missing, unexpected = net.load_state_dict(ckpt["state_dict"], strict=False)
    missing = [k for k in missing if frozen is None or not k.startswith(frozen)]
    if missing or unexpected:
        raise TrainingError(f"{path}: not {cls.__name__} weights of this version (missing {missing}, "
                            f"unexpected {unexpected})")
    return net.eval()


def train_network(net: torch.nn.Module, opt: torch.optim.Optimizer, state: TrainState, loss_fn, *, what: str,
                  iterations: int, lr: float, report_every: int, run_config: dict, checkpoint: Path | None = None,
                  warmup: int = 0, clip_grad: float | None = None, validate=None, on_best=None) -> None:
    """The one training loop: cosine-decayed ``lr`` (after a linear ``warmup``), one
    ``loss_fn(rng)`` step at a time, a progress line and a checkpoint every ``report_every``
    steps. ``validate() -> {"val": error, ...}`` runs at each report with the net in eval
    mode; ``on_best(step, error)`` hears of each new best (to write those weights). Resumes
    from ``checkpoint`` when it was written with ``run_config``; a stale one is refused."""
    if checkpoint is not None and load_checkpoint(checkpoint, net, opt, state, run_config):
        print(f"resumed from {checkpoint} at step {state.step}"
              + (f" (best validation {state.best:.3f})" if validate is not None else ""))
    progress = Progress(iterations, what, state.step)
    running: list[float] = []
    while state.step < iterations:
        net.train()
        warm = min(1.0, (state.step + 1) / warmup) if warmup > 0 else 1.0
        for group in opt.param_groups:  # a function of the step, so resuming keeps it
            group["lr"] = lr * warm * 0.5 * (1 + np.cos(np.pi * state.step / iterations))
        loss = loss_fn(state.rng)
        opt.zero_grad()
        loss.backward()
        if clip_grad is not None:
            torch.nn.utils.clip_grad_norm_(net.parameters(), clip_grad)
        opt.step()
        state.step += 1
        running.append(loss.item())
        if state.step % report_every == 0 or state.step == iterations:
            metrics = {"loss": float(np.mean(running))}
            running = []
            if validate is not None:
                net.eval()
                metrics.update(validate())
                if metrics["val"] < state.best:
                    state.best = metrics["val"]
                    if on_best is not None:
                        on_best(state.step, state.best)
            progress.report(state.step, **metrics)
            if checkpoint is not None:
                save_checkpoint(checkpoint, net, opt, state, run_config)
    net.eval()
