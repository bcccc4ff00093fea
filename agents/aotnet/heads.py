"""AOTNet's heads: ontology classifiers and per-AOT parameter estimators (all 3-layer ReLU MLPs)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from agents.aotnet import aot_adapter as aot
from agents.aotnet.mlp import mlp


def rotation_6d(x: Tensor) -> Tensor:
    """(..., 6) -> (..., 3, 3) rotation by Gram-Schmidt on two vectors (Zhou et al. 2019)."""
    a, b = x[..., :3], x[..., 3:]
    c1 = a / a.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    b = b - (c1 * b).sum(-1, keepdim=True) * c1
    c2 = b / b.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    return torch.stack([c1, c2, torch.linalg.cross(c1, c2)], -1)


class TemplateEstimator(nn.Module):
    """Parameters and pose of one geometric AOT: `P_i = MLP_i([E(cloud), R_w, R_i])`.

    `R_w` is a learnable latent code of the whole AOT, `R_i` one per basic part; part i's MLP
    predicts only the free parameters that part owns (constraint-fixed ones are dropped). The pose
    comes from `MLP_w([E(cloud), R_w])`. Each parameter is a sigmoid mapped into its valid range
    (`aot_adapter.from_unit`), so every prediction is a valid instance.
    """

    def __init__(self, name: str, feat_dim: int, num_params: int, latent: int = 32, hidden: int = 256):
        super().__init__()
        self.name, self.num_params = name, num_params
        self.part_indices = [idx for _, idx in aot.parts(name)]
        self.code_w = nn.Parameter(torch.randn(latent) * 0.1)
        self.code_parts = nn.Parameter(torch.randn(len(self.part_indices), latent) * 0.1)
        self.part_mlps = nn.ModuleList(mlp(feat_dim + 2 * latent, hidden, len(i)) for i in self.part_indices)
        self.pose_mlp = mlp(feat_dim + latent, hidden, 9)

    def forward(self, feat: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """feat (B, F) -> (unit params (B, n) in [0, 1], params (B, n), pose (B, 6D rot + 3 shift = 9))."""
        b = feat.shape[0]
        rw = self.code_w.expand(b, -1)
        unit = feat.new_full((b, self.num_params), 0.5)  # fixed params stay mid-range until a composite sets them
        for i, (idx, net) in enumerate(zip(self.part_indices, self.part_mlps)):
            z = net(torch.cat([feat, rw, self.code_parts[i].expand(b, -1)], -1))
            unit = unit.index_copy(1, torch.tensor(idx, device=feat.device), torch.sigmoid(z))
        params = aot.from_unit(self.name, unit)
        return unit, params, self.pose_mlp(torch.cat([feat, rw], -1))


class GeometricHeads(nn.Module):
    """Classifier over the geometric AOTs plus one `TemplateEstimator` per AOT."""

    def __init__(self, feat_dim: int, names: list[str], hidden: int = 256):
        super().__init__()
        self.names = list(names)
        self.num_params = [aot.template(n).num_params for n in self.names]
        self.max_params = max(self.num_params)
        self.classifier = mlp(feat_dim, hidden, len(self.names))
        self.estimators = nn.ModuleList(TemplateEstimator(n, feat_dim, k, hidden=hidden)
                                        for n, k in zip(self.names, self.num_params))

    def forward(self, feat: Tensor) -> dict[str, Tensor]:
        """feat (B, F) -> logits (B, T), unit/params (B, T, K) zero-padded, pose9 (B, T, 9)."""
        b, k = feat.shape[0], self.max_params
        units, params, poses = [], [], []
        for est in self.estimators:
            u, p, q = est(feat)
            pad = feat.new_zeros(b, k - est.num_params)
            units.append(torch.cat([u, pad], -1))
            params.append(torch.cat([p, pad], -1))
            poses.append(q)
        return {"logits": self.classifier(feat), "unit": torch.stack(units, 1),
                "params": torch.stack(params, 1), "pose9": torch.stack(poses, 1)}


class KinematicHeads(nn.Module):
    """On the concatenated features of the two clouds: joint-type classifier and joint estimator.

    The estimator has the classifier's architecture with other outputs: a revolute axis (3) and
    pivot (3), a prismatic direction (3), and the motion amount of each type (2).
    """

    def __init__(self, feat_dim: int, hidden: int = 256):
        super().__init__()
        self.classifier = mlp(2 * feat_dim, hidden, 2)
        self.estimator = mlp(2 * feat_dim, hidden, 11)

    def forward(self, feat0: Tensor, feat1: Tensor) -> dict[str, Tensor]:
        """feat0, feat1 (B, F) -> logits (B, 2), axis (B, 3) unit, pivot (B, 3), direction (B, 3)
        unit, amount (B, 2) [revolute rad, prismatic in cloud radii]; pivot in the normalized frame."""
        h = torch.cat([feat0, feat1], -1)
        z = self.estimator(h)
        unit = lambda v: v / v.norm(dim=-1, keepdim=True).clamp(min=1e-6)  # noqa: E731
        return {"logits": self.classifier(h), "axis": unit(z[:, 0:3]), "pivot": z[:, 3:6],
                "direction": unit(z[:, 6:9]), "amount": nn.functional.softplus(z[:, 9:11])}
