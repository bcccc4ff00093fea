"""The kinematic net's correspondence head: where each group of the initial cloud went.

Why: a joint's axis is a property of how points moved, and two globally pooled encodings carry
little of it (the estimator MLP on them learns no revolute axis, docs/aotnet.md). So each initial
group token attends to the final cloud's tokens (two transformer decoder layers); a last attention
over the final group centres, plus a small offset, says where that group's centre went, one MLP
whether it moved at all (static distractors do not) and one whether the final view sees where it
went. The joint then follows in closed form (`model.matched_joint`): a Kabsch fit of the rigid
motion from each centre to its likeliest match (the attention's argmax), weighted by those two
probabilities (`rigid_motion`), and its screw axis (`joint_from_motion`). All in the kinematic net's normalized frame (initial centroid at the origin,
unit RMS radius).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from agents.aotnet.mlp import mlp


class CorrespondenceHead(nn.Module):
    def __init__(self, dim: int, heads: int, layers: int = 2):
        super().__init__()
        layer = nn.TransformerDecoderLayer(dim, heads, 4 * dim, dropout=0.0, batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)
        self.query, self.key = nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.offset = mlp(dim, dim, 3)
        self.moving = mlp(dim, dim, 1)
        self.visible = mlp(dim, dim, 1)

    def forward(self, tokens0: Tensor, centres1: Tensor, tokens1: Tensor) -> dict[str, Tensor]:
        """Group tokens of the initial cloud (B, G, D), centres (B, G1, 3) and tokens (B, G1, D) of the
        final one -> `match_logits` (B, G, G1) over the final centres, `matched` (B, G, 3): where each
        initial centre went; `moving_logit` (B, G): whether it moved; `visible_logit` (B, G):
        whether the final view sees where it went (a turned part shows other faces)."""
        h = self.decoder(tokens0, tokens1)
        att = self.query(h) @ self.key(tokens1).transpose(1, 2) / math.sqrt(h.shape[-1])  # (B, G, G1)
        matched = att.softmax(-1) @ centres1 + self.offset(h)
        return {"match_logits": att, "matched": matched, "moving_logit": self.moving(h)[..., 0],
                "visible_logit": self.visible(h)[..., 0]}


def rigid_motion(source: Tensor, target: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Weighted least-squares rigid motion (Kabsch): source, target (B, G, 3), weight (B, G) >= 0
    -> rotation (B, 3, 3) and translation (B, 3) with target ~ R source + t."""
    w = weight / weight.sum(-1, keepdim=True).clamp(min=1e-9)
    mu_s, mu_t = (w[..., None] * source).sum(1), (w[..., None] * target).sum(1)
    cov = torch.einsum("bg,bgi,bgj->bij", w, source - mu_s[:, None], target - mu_t[:, None])
    u, _, vh = torch.linalg.svd(cov)
    d = torch.det(vh.transpose(1, 2) @ u.transpose(1, 2)).sign()  # a reflection is not a motion
    fix = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    rot = vh.transpose(1, 2) @ fix @ u.transpose(1, 2)
    return rot, mu_t - torch.einsum("bij,bj->bi", rot, mu_s)


def joint_from_motion(rot: Tensor, shift: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """A rigid motion (B, 3, 3), (B, 3) -> its rotation axis (B, 3) unit (right-handed for the turn),
    angle (B,) rad in [0, pi], and pivot (B, 3): the axis' point nearest the origin (the normalized
    frame's initial centroid), solving (I - R) p = t with axis . p = 0 in least squares."""
    skew = torch.stack([rot[:, 2, 1] - rot[:, 1, 2], rot[:, 0, 2] - rot[:, 2, 0], rot[:, 1, 0] - rot[:, 0, 1]], -1)
    sin2 = skew.norm(dim=-1)  # 2 sin(angle)
    axis = skew / sin2[:, None].clamp(min=1e-9)
    angle = torch.atan2(sin2 / 2, (rot.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2)
    a = torch.cat([torch.eye(3).expand_as(rot) - rot, axis[:, None]], 1)  # (B, 4, 3)
    b = torch.cat([shift, torch.zeros_like(shift[:, :1])], 1)[..., None]  # (B, 4, 1)
    pivot = (torch.linalg.pinv(a) @ b)[..., 0]
    return axis, angle, pivot
