"""Optional test-time refinement, starting from the networks' estimates (off unless asked for:
`perceive(refine_steps=...)`).

- `refine`: a few Adam steps on the Point2Mesh loss against the observed cloud adjust the geometric
  AOT's parameters (kept inside their valid range) and pose (a translation and a rotation vector
  composed on the left) so that the observed points lie on the AOT's surface.
- `refine_joint`: the joint fit of one template (`joint_fit.fit_template`) started from the given
  estimate, on the part's two placements alone. (`perceive` always runs the full joint fit.)
"""

from __future__ import annotations

import torch
from torch import Tensor

from agents.aotnet import aot_adapter as aot
from agents.aotnet.data import axis_angle_matrix
from agents.aotnet.joint_fit import fit_template


@torch.enable_grad()  # a descent, also when called under no_grad (a torchrl collector)
def refine(name: str, params: Tensor, pose: Tensor, cloud: Tensor, steps: int = 20,
           lr: float = 0.005) -> tuple[Tensor, Tensor]:
    """params (K,), pose (4, 4), cloud (P, 3) world -> refined (params (K,), pose (4, 4))."""
    p = params.detach().clone().requires_grad_(True)
    shift = torch.zeros(3, requires_grad=True)
    rotvec = torch.zeros(3, requires_grad=True)
    opt = torch.optim.Adam([p, shift, rotvec], lr=lr)
    for _ in range(steps):
        loss = aot.point2mesh(name, p[None], _compose(pose, rotvec, shift)[None], cloud[None]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            p.copy_(aot.from_unit(name, aot.to_unit(name, p[None]))[0])  # back into the valid range
    return p.detach(), _compose(pose, rotvec, shift).detach()


def _compose(pose: Tensor, rotvec: Tensor, shift: Tensor) -> Tensor:
    """pose (4, 4) rotated by rotvec (3,) about its own origin, then moved by shift (3,)."""
    angle = rotvec.norm() + 1e-9
    out = pose.clone()
    out[:3, :3] = axis_angle_matrix((rotvec / angle)[None], angle[None])[0] @ pose[:3, :3]
    out[:3, 3] = pose[:3, 3] + shift
    return out


def refine_joint(kind: str, axis: Tensor, pivot: Tensor | None, amount: float, part0: Tensor, part1: Tensor,
                 steps: int = 30, points: int = 512) -> tuple[Tensor, Tensor | None, float]:
    """The `kind` joint moving part0 (N, 3) onto part1 (M, 3), from the estimate (axis (3,), pivot (3,)
    or None, amount) and the fit's own starts: (axis (3,), pivot (3,) or None, amount)."""
    fit = fit_template(kind, part0, part1, part0, (axis / axis.norm().clamp_min(1e-9), pivot, amount), steps, points)
    return fit.axis, fit.pivot, fit.amount
