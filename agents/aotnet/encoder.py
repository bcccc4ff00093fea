"""Point-BERT-style point-cloud encoder (Yu et al. 2022), as AOTNet uses it.

cloud -> farthest-point-sampled group centres -> kNN groups -> one mini-PointNet token per group
(+ a positional embedding of its centre) -> a standard transformer encoder -> one feature vector
(the class token concatenated with the max over the group tokens).

`EncoderConfig.preset("paper")` is the paper's size (2048 points, 128 groups of 32, 12 layers,
6 heads, width 384); the default is a smaller one that trains on a CPU (see docs/aotnet.md for
the measured trade-off).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import torch
from torch import Tensor, nn

from agents.aotnet.mlp import mlp

Preset = Literal["tiny", "default", "paper"]


@dataclass(frozen=True)
class EncoderConfig:
    points: int = 1024
    """The input cloud is subsampled (or repeated) to this many points."""
    groups: int = 64
    """Number of farthest-point-sampled group centres (= tokens)."""
    group_size: int = 32
    """Points per kNN group."""
    dim: int = 192
    """Token width."""
    depth: int = 4
    """Transformer layers."""
    heads: int = 4
    """Attention heads."""

    @staticmethod
    def preset(name: Preset) -> "EncoderConfig":
        """`tiny` (tests), `default` (CPU training), `paper` (the paper's Point-BERT size)."""
        presets = {
            "tiny": EncoderConfig(points=256, groups=16, group_size=16, dim=32, depth=1, heads=2),
            "default": EncoderConfig(),
            "paper": EncoderConfig(points=2048, groups=128, group_size=32, dim=384, depth=12, heads=6),
        }
        if name not in presets:
            raise KeyError(f"unknown encoder preset {name!r}; valid: {', '.join(presets)}")
        return replace(presets[name])


def subsample(cloud: Tensor, n: int) -> Tensor:
    """(B, N, 3) -> (B, n, 3) by evenly spaced indices (deterministic; repeats points when N < n)."""
    idx = torch.linspace(0, cloud.shape[1] - 1e-3, n, device=cloud.device).floor().long()
    return cloud[:, idx]


def farthest_point_sample(x: Tensor, m: int) -> Tensor:
    """Indices (B, m) of m farthest-point-sampled points of x: (B, N, 3), starting at point 0."""
    b, n, _ = x.shape
    idx = torch.zeros(b, m, dtype=torch.long, device=x.device)
    dist = torch.full((b, n), float("inf"), device=x.device)
    last = torch.zeros(b, dtype=torch.long, device=x.device)
    rows = torch.arange(b, device=x.device)
    for i in range(m):
        idx[:, i] = last
        d = (x - x[rows, last][:, None]).pow(2).sum(-1)
        dist = torch.minimum(dist, d)
        last = dist.argmax(-1)
    return idx


def group(x: Tensor, groups: int, size: int) -> tuple[Tensor, Tensor]:
    """FPS centres (B, G, 3) and their kNN neighbourhoods relative to the centre (B, G, k, 3)."""
    rows = torch.arange(x.shape[0], device=x.device)[:, None]
    centres = x[rows, farthest_point_sample(x, groups)]
    knn = torch.cdist(centres, x).topk(min(size, x.shape[1]), dim=-1, largest=False).indices
    neighbours = x[rows[..., None], knn]
    return centres, neighbours - centres[:, :, None]


class PointEncoder(nn.Module):
    """cloud (B, N, 3), already centred and scaled by the caller -> feature (B, out_dim)."""

    def __init__(self, cfg: EncoderConfig = EncoderConfig()):
        super().__init__()
        self.cfg = cfg
        self.token = mlp(3, cfg.dim, cfg.dim)  # mini-PointNet: shared per-point MLP, then max-pool
        self.position = mlp(3, cfg.dim, cfg.dim)
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.dim))
        self.cls_position = nn.Parameter(torch.randn(1, 1, cfg.dim) * 0.02)
        layer = nn.TransformerEncoderLayer(cfg.dim, cfg.heads, 4 * cfg.dim, dropout=0.0,
                                           batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.dim)

    @property
    def out_dim(self) -> int:
        return 2 * self.cfg.dim

    def tokens(self, cloud: Tensor) -> tuple[Tensor, Tensor]:
        """cloud (B, N, 3) -> group centres (B, G, 3) and the encoded tokens (B, 1 + G, dim), class token first."""
        x = subsample(cloud, self.cfg.points)
        centres, local = group(x, self.cfg.groups, self.cfg.group_size)
        tokens = self.token(local).max(dim=2).values  # (B, G, dim)
        b = tokens.shape[0]
        h = torch.cat([self.cls.expand(b, -1, -1), tokens], 1)
        h = h + torch.cat([self.cls_position.expand(b, -1, -1), self.position(centres)], 1)
        return centres, self.norm(self.transformer(h))

    @staticmethod
    def pool(h: Tensor) -> Tensor:
        """Encoded tokens (B, 1 + G, dim) -> feature (B, 2 dim): the class token and the max over the groups."""
        return torch.cat([h[:, 0], h[:, 1:].max(1).values], -1)

    def forward(self, cloud: Tensor) -> Tensor:
        return self.pool(self.tokens(cloud)[1])
