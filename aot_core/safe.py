"""Gradient-safe elementary operations: exact values, finite gradients at degenerate points.

`sqrt` has an infinite derivative at 0 and `x / |x|` is 0/0 there; these helpers return the exact
value and a zero (sub)gradient instead, via the "double where" pattern.
"""

from __future__ import annotations

import torch

Tensor = torch.Tensor
_TINY = 1e-30


def safe_norm(v: Tensor, dim: int = -1, keepdim: bool = False) -> Tensor:
    """Euclidean norm along `dim`, exact, with gradient 0 (not NaN) at v = 0. v: (..., D) -> (...)."""
    sq = (v * v).sum(dim, keepdim=keepdim)
    pos = sq > _TINY
    return torch.where(pos, torch.sqrt(torch.where(pos, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def safe_div(a: Tensor, b: Tensor, fallback: float = 0.0) -> Tensor:
    """a / b where |b| > tiny, else `fallback`, with finite gradients. Broadcasting shapes."""
    ok = b.abs() > _TINY
    return torch.where(ok, a / torch.where(ok, b, torch.ones_like(b)), torch.full_like(a * b, fallback))


def segment_distance(p: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """Distance from points to segments [a, b] (any dimension D). p, a, b: (..., D) -> (...)."""
    ab, ap = b - a, p - a
    h = safe_div((ap * ab).sum(-1), (ab * ab).sum(-1)).clamp(0.0, 1.0)
    return safe_norm(ap - h[..., None] * ab)


def extrude(d2: Tensor, z: Tensor, half_height: Tensor) -> Tensor:
    """Exact SDF of a 2D shape (exact 2D SDF `d2`) extruded over |z| <= half_height. All (...) -> (...)."""
    w = torch.stack([d2, z.abs() - half_height], -1)
    return w.amax(-1).clamp_max(0.0) + safe_norm(w.clamp_min(0.0))
