"""Optional test-time refinement, starting from the networks' estimates (off unless asked for:
`perceive(refine_steps=...)`).

- `refine`: a few Adam steps on the Point2Mesh loss against the observed cloud adjust the geometric
  AOT's parameters (kept inside their valid range) and pose (a translation and a rotation vector
  composed on the left) so that the observed points lie on the AOT's surface.
- `fit_joint_motion` / `refine_joint`: a few Adam steps on the directed Chamfer distance from the
  moved initial part to the final part adjust the joint (revolute axis, pivot, angle; or prismatic
  direction and distance), from the network's estimate and several geometric starts at once (the
  lowest residual wins).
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


def directed_chamfer(a: Tensor, b: Tensor, trim: float = 0.3) -> Tensor:
    """Trimmed mean distance from the points of a (..., N, 3) to their nearest points of b (..., M, 3) -> (...).

    The joint fit moves the initial part onto the final one. Only initial -> final is scored, since
    the final view also shows surfaces the initial one hid (a drawer's sides, a door's inner face);
    and the worst `trim` fraction of the points is ignored, since the segmentation also labels as
    moving the static surfaces that the opened part hides in the final view.
    """
    with torch.no_grad():
        ab = torch.cdist(a, b).argmin(-1)
    near = torch.gather(b, -2, ab[..., None].expand(*ab.shape, 3))
    d = (a - near).pow(2).sum(-1).add(1e-12).sqrt()
    keep = max(1, int(round((1 - trim) * d.shape[-1])))
    return d.topk(keep, dim=-1, largest=False).values.mean(-1)


def _pivot_from_centroids(u: Tensor, angle: Tensor, c0: Tensor, c1: Tensor) -> Tensor:
    """Pivots (H, 3) of rotations about unit axes u (H, 3) by angle (H,) that carry c0 (3,) to c1 (3,)
    as closely as possible: the least-squares solution of (I - R) p = c1 - R c0 (singular along u)."""
    r = axis_angle_matrix(u, angle)
    eye = torch.eye(3).expand_as(r)
    rhs = c1[None] - torch.einsum("hij,j->hi", r, c0)
    return torch.einsum("hij,hj->hi", torch.linalg.pinv(eye - r), rhs)


def fit_joint_motion(kind: str, axis: Tensor, pivot: Tensor | None, amount: float, part0: Tensor, part1: Tensor,
                     steps: int = 60, lr: float = 0.02, points: int = 384
                     ) -> tuple[Tensor, Tensor | None, float, float]:
    """Fit a joint so that moving the part's initial points lands them on its final points.

    kind: `revolute` (axis (3,) unit, pivot (3,), amount rad) or `prismatic` (axis = direction, amount m);
    part0 (N, 3), part1 (M, 3): the moving part's initial and final points, world frame.
    Minimizes `directed_chamfer(motion(part0), part1)` with Adam, in coordinates centred on part0
    and scaled by its RMS radius, from several starts at once: the given estimate, and each
    principal axis of the swept points and each world axis with both signs, (revolute) at a few
    angles, each with the pivot that carries the initial centroid to the final one, or (prismatic)
    at the centroid displacement's length and twice it; also the centroid displacement itself.
    The start that ends lowest wins. Returns (axis (3,), pivot (3,) or None, amount, residual in m).
    """
    from agents.aotnet.encoder import subsample

    centre = part0.mean(0)
    scale = (part0 - centre).pow(2).sum(-1).mean().sqrt().clamp(min=1e-4)
    a = subsample(((part0 - centre) / scale)[None], points)[0]
    b = subsample(((part1 - centre) / scale)[None], points)[0]
    # Candidate directions: the estimate, the swept points' principal axes and the world axes (the
    # world is z-up and objects stand upright, so hinges and slides often align with it), both signs.
    pca = _principal_axes(torch.cat([a, b]))
    basis = torch.cat([pca, torch.eye(3)])
    dirs = torch.cat([axis[None] / axis.norm().clamp_min(1e-9), basis, -basis])  # (13, 3)
    if kind == "prismatic":
        disp = (b.mean(0) - a.mean(0)).norm().clamp_min(0.05)
        starts = torch.cat([(axis * amount / scale)[None], (b.mean(0) - a.mean(0))[None],
                            dirs[1:] * disp, dirs[1:] * 2 * disp])  # (H, 3)
        t = starts.detach().clone().requires_grad_(True)
        opt = torch.optim.Adam([t], lr=lr)
        for _ in range(steps):
            loss = directed_chamfer(a[None] + t[:, None], b[None].expand(t.shape[0], -1, -1))
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
        with torch.no_grad():
            cost = directed_chamfer(a[None] + t[:, None], b[None].expand(t.shape[0], -1, -1))
            best = t.detach()[cost.argmin()]
        return best / best.norm().clamp(min=1e-9), None, float(best.norm() * scale), float(cost.min() * scale)
    angles = torch.tensor([max(amount, 0.3), 0.6, 1.2, 1.8])
    u = dirs.repeat_interleave(len(angles), 0)  # (H, 3)
    ang = angles.repeat(len(dirs))  # (H,)
    p0 = _pivot_from_centroids(u, ang, a.mean(0), b.mean(0))
    if pivot is not None:
        p0[: len(angles)] = (pivot - centre) / scale  # the given estimate keeps its own pivot
    rotvec = (u * ang[:, None]).detach().clone().requires_grad_(True)
    p = p0.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([rotvec, p], lr=lr)

    def moved() -> Tensor:
        angle = rotvec.norm(dim=-1) + 1e-9
        r = axis_angle_matrix(rotvec / angle[:, None], angle)  # (H, 3, 3)
        return torch.einsum("hij,hpj->hpi", r, a[None] - p[:, None]) + p[:, None]

    target = b[None].expand(rotvec.shape[0], -1, -1)
    for _ in range(steps):
        loss = directed_chamfer(moved(), target)
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
    with torch.no_grad():
        cost = directed_chamfer(moved(), target)
        i = int(cost.argmin())
        w, q = rotvec[i].detach(), p[i].detach()
    u = w / w.norm().clamp(min=1e-9)
    q = q - (q * u).sum() * u  # the axis point closest to the part's centroid
    return u, centre + scale * q, float(w.norm()), float(cost[i] * scale)


def refine_joint(kind: str, axis: Tensor, pivot: Tensor | None, amount: float, part0: Tensor, part1: Tensor,
                 steps: int = 30, lr: float = 0.02, points: int = 512) -> tuple[Tensor, Tensor | None, float]:
    """`fit_joint_motion` without its residual: (axis (3,), pivot (3,) or None, amount)."""
    return fit_joint_motion(kind, axis, pivot, amount, part0, part1, steps, lr, points)[:3]
