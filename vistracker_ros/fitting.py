"""Shared kernels of the paper's optimisations (the SMPL-T prefit's Eq. 1 now, the joint
optimisation's Eq. 2–5 next): an energy as a list of named, weighted terms, the optimiser
driver with a hard bound on evaluations and time, the robust function, the multiscale
basis for offsets along time, and the smoothing of a translation track."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

__all__ = ["Term", "energy", "geman_mcclure", "hat_basis", "local_line", "optimise", "smooth_track"]


@dataclass(frozen=True)
class Term:
    """One term of an energy: ``weight × value(*args)``; ``value`` returns a scalar tensor, or
    None where the term does not apply (an acceleration over fewer than three frames)."""

    name: str
    weight: float
    value: Callable[..., torch.Tensor | None]


def energy(terms: list[Term], *args) -> torch.Tensor:
    """Σ weight × value over the terms that apply, summed in their order."""
    total = None
    for term in terms:
        value = term.value(*args)
        if value is not None:
            total = term.weight * value if total is None else total + term.weight * value
    if total is None:
        raise ValueError("no term of the energy applies: " + ", ".join(t.name for t in terms))
    return total


def geman_mcclure(residual: torch.Tensor, sigma: float) -> torch.Tensor:
    """(..., D) residuals → (...,) Geman–McClure ρ = σ²r² / (r² + σ²): quadratic near 0, at most σ²,
    so gross errors count little (the paper's robust function of Eq. 1)."""
    r2 = (residual ** 2).sum(-1)
    return sigma ** 2 * r2 / (r2 + sigma ** 2)



class _OutOfEvaluations(Exception):
    pass


def optimise(params: dict[str, torch.Tensor], loss_fn, iterations: int, lr: float, method: str = "adam",
              seconds: float | None = None) -> float:
    """Minimise ``loss_fn`` over the tensors of ``params`` that require grad; the final loss.
    ``iterations``: Adam steps, or L-BFGS loss evaluations (strong Wolfe line search).
    ``seconds``: also stop once this much time has passed (after one evaluation at least).

    torch's L-BFGS checks ``max_eval`` only between iterations, and a line search may run
    past it; a window's time budget needs a hard bound, so the closure stops the search at
    ``iterations`` evaluations and the best point evaluated is kept."""
    if method not in ("adam", "lbfgs"):
        raise ValueError(f"unknown optimiser {method!r}: use 'adam' or 'lbfgs'")
    variables = [p for p in params.values() if p.requires_grad]
    if iterations <= 0:
        return float("nan")
    stop = float("inf") if seconds is None else time.perf_counter() + seconds
    if method == "lbfgs":
        opt = torch.optim.LBFGS(variables, lr=1.0, max_iter=iterations, max_eval=iterations, history_size=20,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-9, tolerance_change=1e-12)
        evaluations, best_loss, best = 0, float("inf"), None

        def closure():
            nonlocal evaluations, best_loss, best
            if evaluations == iterations or (evaluations > 0 and time.perf_counter() > stop):
                raise _OutOfEvaluations
            evaluations += 1
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            if loss.item() < best_loss:
                best_loss, best = loss.item(), [v.detach().clone() for v in variables]
            return loss

        try:
            opt.step(closure)
        except _OutOfEvaluations:
            pass
        if best is None:   # no finite loss was seen
            return float("nan")
        with torch.no_grad():
            for v, b in zip(variables, best):
                v.copy_(b)
        return best_loss
    opt = torch.optim.Adam(variables, lr=lr)
    loss = torch.zeros(())
    for i in range(iterations):
        if i > 0 and time.perf_counter() > stop:
            break
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    return float(loss.detach())



def local_line(y: np.ndarray, sigma: float) -> np.ndarray:
    """(T,) → (T,): at each frame, the value of a line fitted to its neighbours with Gaussian
    weights of width ``sigma`` frames. Inside the track this is a Gaussian smoothing; at the
    ends it follows the trend, where a padded filter (scipy's gaussian_filter1d) pulls the
    last values back towards the earlier ones. Local linear regression: no scipy routine."""
    d = np.arange(len(y))[None, :] - np.arange(len(y))[:, None]
    w = np.exp(-0.5 * (d / sigma) ** 2)
    s0, s1, s2 = w.sum(1), (w * d).sum(1), (w * d * d).sum(1)
    y0, y1 = w @ y, (w * d) @ y
    return (s2 * y0 - s1 * y1) / (s0 * s2 - s1 ** 2)


def smooth_track(transl: torch.Tensor, frames: int) -> torch.Tensor:
    """(T, 3) per-frame translations → the same with their depths median-filtered, then
    smoothed by a local line fit (``local_line``, width ``frames``), each moved along its
    own viewing ray. Each frame's depth from its keypoints alone is noisy, and a person's
    distance changes smoothly; where the body appears in the image is measured well and
    stays. The line fit matters at the last frames, which a stream's window ends on: a
    filter padded there would pull a person walking away back to where they were, and the
    next window would jump to catch up."""
    from scipy.ndimage import median_filter

    x = transl.numpy().astype(np.float64)
    if len(x) < 3:
        return transl
    z = median_filter(x[:, 2], size=min(2 * frames + 1, (len(x) - 1) // 2 * 2 + 1), mode="nearest")
    z = local_line(z, float(frames))
    return torch.as_tensor(x * (z / x[:, 2])[:, None], dtype=torch.float32)


def hat_basis(frames: int) -> torch.Tensor:
    """(T, N) linear hat functions over T frames at spacings 1, 2, 4, … up to T.

    The fit's offsets are B·c: a coefficient of a wide hat moves a whole span of frames at
    once, which the acceleration term would otherwise let L-BFGS do only in many small
    steps (it couples each frame to its neighbours, so a depth correction spreads slowly).
    Written here: a multigrid-like change of variables, which neither torch nor scipy has.
    """
    t = torch.arange(frames, dtype=torch.float32)[:, None]
    hats, spacing = [], 1
    while True:
        knots = torch.arange(0, frames - 1 + spacing, spacing, dtype=torch.float32)[None]
        hats.append((1 - (t - knots).abs() / spacing).clamp_min(0))
        if spacing >= frames - 1:
            return torch.cat(hats, 1)
        spacing *= 2


