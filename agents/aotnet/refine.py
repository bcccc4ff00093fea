"""Optional test-time refinement, starting from the networks' estimates (off unless asked for:
`perceive(refine_steps=...)`).

- `refine`: a few Adam steps on the Point2Mesh loss against the observed cloud adjust the geometric
  AOT's parameters (kept inside their valid range) and pose (a translation and a rotation vector
  composed on the left) so that the observed points lie on the AOT's surface.
- `refine_joint`: a few Adam steps on the Chamfer distance between the moved initial part and the
  final part adjust the joint (revolute axis, pivot, angle; or prismatic direction and distance),
  from the network's estimate and a few geometric starts at once (the lowest Chamfer wins).
"""

from __future__ import annotations

import torch
from torch import Tensor

from agents.aotnet import aot_adapter as aot
from agents.aotnet.data import axis_angle_matrix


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


def chamfer(a: Tensor, b: Tensor) -> Tensor:
    """Symmetric Chamfer distance (mean nearest-neighbour distance both ways): a (..., N, 3), b (..., M, 3) -> (...).

    Nearest neighbours are found without autograd; only the matched pairs' distances carry gradient
    (the same subgradient as a min over all pairs, at O(N + M) backward cost instead of O(N M)).
    """
    with torch.no_grad():
        d = torch.cdist(a, b)
        ab, ba = d.argmin(-1), d.argmin(-2)
    pick = lambda x, i: torch.gather(x, -2, i[..., None].expand(*i.shape, 3))  # noqa: E731
    dist = lambda x, y: (x - y).pow(2).sum(-1).add(1e-12).sqrt().mean(-1)  # noqa: E731  (no sqrt(0) NaN grads)
    return dist(a, pick(b, ab)) + dist(b, pick(a, ba))


def _principal_axes(x: Tensor) -> Tensor:
    """(3, 3): the principal axes (rows) of points x (N, 3)."""
    c = x - x.mean(0)
    return torch.linalg.eigh(c.T @ c)[1].T


def refine_joint(kind: str, axis: Tensor, pivot: Tensor | None, amount: float, part0: Tensor, part1: Tensor,
                 steps: int = 30, lr: float = 0.02, points: int = 512) -> tuple[Tensor, Tensor | None, float]:
    """Adjust a joint estimate so that moving the part's initial points lands them on its final points.

    kind: `revolute` (axis (3,) unit, pivot (3,), amount rad) or `prismatic` (axis = direction, amount m);
    part0 (N, 3), part1 (M, 3): the moving part's initial and final points, world frame.
    Minimizes the Chamfer distance between motion(part0) and part1 with Adam, in coordinates centred
    on part0 and scaled by its RMS radius, from several starts at once: the network's estimate, and
    (revolute) each principal axis of the swept points with both signs, or (prismatic) the centroid
    displacement; the start that ends with the lowest Chamfer wins. Returns (axis (3,), pivot (3,) or
    None, amount).
    """
    from agents.aotnet.encoder import subsample

    centre = part0.mean(0)
    scale = (part0 - centre).pow(2).sum(-1).mean().sqrt().clamp(min=1e-4)
    a = subsample(((part0 - centre) / scale)[None], points)[0]
    b = subsample(((part1 - centre) / scale)[None], points)[0]
    if kind == "prismatic":
        starts = torch.stack([axis * amount / scale, b.mean(0) - a.mean(0)])  # (H, 3)
        t = starts.detach().clone().requires_grad_(True)
        opt = torch.optim.Adam([t], lr=lr)
        for _ in range(steps):
            loss = chamfer(a[None] + t[:, None], b[None].expand(t.shape[0], -1, -1))
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
        with torch.no_grad():
            best = t.detach()[chamfer(a[None] + t[:, None], b[None].expand(t.shape[0], -1, -1)).argmin()]
        return best / best.norm().clamp(min=1e-9), None, float(best.norm() * scale)
    pca = _principal_axes(torch.cat([a, b]))
    dirs = torch.cat([axis[None], pca, -pca])  # (7, 3)
    angle0 = max(amount, 0.3)
    rotvec = (dirs * angle0).detach().clone().requires_grad_(True)
    mid = (a.mean(0) + b.mean(0)) / 2
    p = torch.cat([((pivot - centre) / scale)[None], mid.expand(6, 3)]).detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([rotvec, p], lr=lr)

    def moved() -> Tensor:
        angle = rotvec.norm(dim=-1) + 1e-9
        r = axis_angle_matrix(rotvec / angle[:, None], angle)  # (H, 3, 3)
        return torch.einsum("hij,hpj->hpi", r, a[None] - p[:, None]) + p[:, None]

    for _ in range(steps):
        loss = chamfer(moved(), b[None].expand(rotvec.shape[0], -1, -1))
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
    with torch.no_grad():
        i = int(chamfer(moved(), b[None].expand(rotvec.shape[0], -1, -1)).argmin())
        w, q = rotvec[i].detach(), p[i].detach()
    u = w / w.norm().clamp(min=1e-9)
    q = q - (q * u).sum() * u  # the axis point closest to the part's centroid
    return u, centre + scale * q, float(w.norm())
