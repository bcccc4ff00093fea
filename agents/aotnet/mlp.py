"""The one MLP AOTNet uses everywhere: three linear layers with ReLU between them."""

from __future__ import annotations

from torch import nn


def mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """Linear -> ReLU -> Linear -> ReLU -> Linear; acts on the last axis of any (..., in_dim) input."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden), nn.ReLU(),
        nn.Linear(hidden, hidden), nn.ReLU(),
        nn.Linear(hidden, out_dim),
    )
