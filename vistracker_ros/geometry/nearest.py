"""Nearest-neighbour search between batched point sets, for the fits' Chamfer-like terms.

The fits take each point's distance to its nearest partner with the gradient of the minimum.
The partner is found without the autograd graph and the distance taken to it alone:
differentiating the whole distance matrix (``cdist(...).min()``) costs 20× the rest of a fit.
"""
from __future__ import annotations

import torch

__all__ = ["nearest_distance", "nearest_index"]


def nearest_index(a: torch.Tensor, b: torch.Tensor, b_valid: torch.Tensor | None = None,
                  labels: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """(T, N, D), (T, M, D) → (T, N) int64: the index in b of each point of a's nearest valid
    point (``b_valid`` (T, M)), with ``labels`` (T, N), (T, M): of the same label. Without
    the graph."""
    with torch.no_grad():
        # The squared distances as torch.cdist computes them (for sets over 25 points, the matrix
        # product of the points padded with their squared norms, clamped at 0), less its square
        # root: the same partners (all 12 million searches of test001's online object stage), and
        # the root cost a third of the search. The matrix product in numpy, or without the clamp,
        # is faster and orders near-equal partners otherwise (65 and 116 of those searches); so
        # does the plain |a|² − 2a·b + |b|², and the fits' paths follow such ties (the prefit's
        # person-mask term moved test018's windowed fit from 5.9 to 13.2 cm at w=10).
        if max(a.shape[1], b.shape[1]) <= 25:   # cdist takes the differences themselves there
            d = torch.cdist(a, b)
        else:
            a_norm, b_norm = a.pow(2).sum(-1, keepdim=True), b.pow(2).sum(-1, keepdim=True)
            d = torch.cat([a.mul(-2), a_norm, torch.ones_like(a_norm)], -1).matmul(
                torch.cat([b, torch.ones_like(b_norm), b_norm], -1).mT).clamp_min_(0)
        if b_valid is not None:
            d = d.masked_fill(~b_valid[:, None], float("inf"))
        if labels is not None:
            d = d.masked_fill(labels[0][:, :, None] != labels[1][:, None], float("inf"))
        # numpy's argmin is vectorised, torch's (2.13, CPU) is not: ten times faster here.
        return torch.from_numpy(d.numpy().argmin(2))


def nearest_distance(a: torch.Tensor, b: torch.Tensor, b_valid: torch.Tensor | None = None,
                     labels: tuple[torch.Tensor, torch.Tensor] | None = None, eps: float = 1e-12) -> torch.Tensor:
    """(T, N, D), (T, M, D) → (T, N) the distance from each point of a to its nearest valid
    point of b (see ``nearest_index``), differentiable in both; ``eps`` (squared units) keeps
    the gradient finite where they coincide."""
    idx = nearest_index(a, b, b_valid, labels)
    nearest = torch.gather(b, 1, idx[..., None].expand(-1, -1, b.shape[-1]))
    return (a - nearest).pow(2).sum(-1).clamp(min=eps).sqrt()
