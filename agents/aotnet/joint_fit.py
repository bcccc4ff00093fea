"""The kinematic AOT from the part's two placements: fit a revolute and a prismatic joint, keep the better.

Each template is fitted by Adam from many starts at once (`fit_motion`): the network's estimate, and
each principal axis of the swept points and each world axis with both signs, at a few angles or
distances. The objective is a trimmed directed Chamfer distance (`trimmed_chamfer`):
- normally from the part's initial points, moved, to its final points. Only that direction: the final
  view also shows surfaces the initial one could not (a door's inner face, a drawer's sides);
- but when the part hid most of its own initial placement (a drawer pulled towards the camera covers
  where its front was, so segmentation finds few initial points, `segment.py`), from its final points,
  moved back, to the whole initial cloud (where its front still is), ignoring the half that lands
  hidden inside the object (`HIDDEN_TRIM`).

Priors choose:
- attachment (`ATTACH_WEIGHT`) and minimal motion (`ANGLE_WEIGHT`) rank the revolute starts: a part
  turns about an axis that touches it (a hinge edge, a knob's centre, a handle's ends), by no more
  than it must. Without them a flat part is ambiguous: rotating a door the other way by
  (angle - pi) about an axis off the door lands its face on the same plane, and so do half-turns
  about axes through the door.
- Occam (`fit_joint`): the templates compare by cost, and prismatic wins ties, since a revolute
  joint of large radius can mimic a translation but not the reverse.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from agents.aotnet.data import axis_angle_matrix
from agents.aotnet.encoder import subsample
from agents.aotnet.model import rms_radius

TRIM = 0.3
"""Fraction of worst-matched points the forward Chamfer ignores (segmentation errors, occlusion)."""
HIDDEN_TRIM = 0.5
"""The same for the backward fit, where the part's sides and inside land hidden in the initial object."""
MIN_INITIAL_FRACTION, MIN_INITIAL_POINTS = 0.3, 20
"""The forward fit needs this many initial part points, absolute and relative to the final ones."""
ATTACH_WEIGHT = 0.1
"""Weight of the revolute axis' distance to the part (in units of the part's RMS radius) in the choice."""
ANGLE_WEIGHT = 0.02
"""Weight of the rotation angle (rad, against costs in part radii) in the same choice: the smaller
motion wins among equally good fits, since the other symmetric flips of a flat part (about its
normal or its in-plane axis across the hinge) compose with the true opening into half-turns."""
REVOLUTE_ANGLES = (0.3, 0.6, 1.2, 1.8)
"""Start angles (rad) of the revolute fit. Larger starts find the flat parts' symmetric flips (a
rotation by about pi through the part that lands a door on its own final plane); larger true angles
(a bucket handle's ~150 degrees) are reached by the descent."""
FIT_POINTS = 384
"""Points of each cloud used by the fit."""


@dataclass
class JointFit:
    kind: str
    """`revolute` or `prismatic`."""
    axis: Tensor
    """(3,) unit axis (revolute) or direction (prismatic), world; positive motion opens."""
    pivot: Tensor | None
    """(3,) the axis point nearest the part's centre, world (revolute), else None."""
    amount: float
    """Motion from the initial to the final placement: rad or m (non-negative)."""
    cost: float
    """The chosen start's trimmed Chamfer distance, m."""
    backward: bool
    """Whether the fit ran from the final placement back to the initial cloud."""

    def move(self, x: Tensor, amount: float | None = None) -> Tensor:
        """Points x (N, 3) moved along the joint by `amount` (default: the fitted motion; negative
        moves back), world frame: (N, 3)."""
        amount = self.amount if amount is None else amount
        if self.kind == "prismatic":
            return x + amount * self.axis
        return move("revolute", (amount * self.axis)[None], self.pivot[None], x)[0]


def trimmed_chamfer(a: Tensor, b: Tensor, trim: float) -> Tensor:
    """Mean distance from the points of a (H, N, 3) to their nearest of b (M, 3), ignoring the worst
    `trim` fraction: (H,). Nearest neighbours are found without autograd (the same subgradient as a
    min over all pairs at O(N) backward cost)."""
    with torch.no_grad():
        # min(dim) rather than argmin: the same index, half the time on the CPU (measured).
        nearest = torch.cdist(a, b[None].expand(a.shape[0], -1, -1)).min(-1).indices
    d = (a - b[nearest]).pow(2).sum(-1).add(1e-12).sqrt()  # +eps: no NaN gradient at distance 0
    keep = max(1, int(round((1 - trim) * d.shape[-1])))
    return d.topk(keep, dim=-1, largest=False).values.mean(-1)


def move(kind: str, vector: Tensor, pivot: Tensor, x: Tensor) -> Tensor:
    """Points x (N, 3) moved by H motions: (H, N, 3). Revolute: rotation vectors (H, 3) about pivots
    (H, 3); prismatic: translations (H, 3), pivots unused."""
    if kind == "prismatic":
        return x[None] + vector[:, None]
    angle = vector.norm(dim=-1) + 1e-9
    r = axis_angle_matrix(vector / angle[:, None], angle)
    return torch.einsum("hij,hpj->hpi", r, x[None] - pivot[:, None]) + pivot[:, None]


def axis_distance(points: Tensor, pivots: Tensor, axes: Tensor) -> Tensor:
    """(H,) distance from each line (pivot (H, 3), unit axis (H, 3)) to its nearest point of points (P, 3)."""
    d = points[None] - pivots[:, None]
    along = (d * axes[:, None]).sum(-1, keepdim=True)
    return (d - along * axes[:, None]).norm(dim=-1).min(-1).values


def principal_axes(x: Tensor) -> Tensor:
    """(3, 3): the principal axes (rows) of points x (N, 3)."""
    c = x - x.mean(0)
    return torch.linalg.eigh(c.T @ c)[1].T


def pivot_from_centroids(u: Tensor, angle: Tensor, c0: Tensor, c1: Tensor) -> Tensor:
    """Pivots (H, 3) of rotations about unit axes u (H, 3) by angle (H,) that carry c0 (3,) to c1 (3,)
    as closely as possible: the least-squares solution of (I - R) p = c1 - R c0 (singular along u)."""
    r = axis_angle_matrix(u, angle)
    rhs = c1[None] - torch.einsum("hij,j->hi", r, c0)
    return torch.einsum("hij,hj->hi", torch.linalg.pinv(torch.eye(3).expand_as(r) - r), rhs)


def _starts(kind: str, source: Tensor, target: Tensor, guess: tuple[Tensor, Tensor | None, float] | None
            ) -> tuple[Tensor, Tensor]:
    """Starting (vectors (H, 3), pivots (H, 3)) of one template; see the module docstring."""
    c0, c1 = source.mean(0), target.mean(0)
    basis = torch.cat([principal_axes(torch.cat([source, target])), torch.eye(3)])
    dirs = torch.cat([basis, -basis])  # (12, 3)
    if kind == "prismatic":
        step = (c1 - c0).norm().clamp_min(0.05)
        vector = torch.cat([(c1 - c0)[None], dirs * step, dirs * 2 * step])
        if guess is not None:
            vector = torch.cat([(guess[0] * guess[2])[None], vector])
        return vector, torch.zeros_like(vector)
    angles = torch.tensor(REVOLUTE_ANGLES)
    u = dirs.repeat_interleave(len(angles), 0)
    angle = angles.repeat(len(dirs))
    vector, pivot = u * angle[:, None], pivot_from_centroids(u, angle, c0, c1)
    if guess is not None and guess[1] is not None:
        vector = torch.cat([(guess[0] * max(guess[2], 0.1))[None], vector])
        pivot = torch.cat([guess[1][None], pivot])
    return vector, pivot


@torch.enable_grad()  # a descent, also when called under no_grad (a torchrl collector)
def fit_motion(kind: str, source: Tensor, target: Tensor, trim: float,
               guess: tuple[Tensor, Tensor | None, float] | None = None, steps: int = 40, lr: float = 0.02
               ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Fit every start of one template moving source (N, 3) onto target (M, 3), both in normalized
    coordinates (centred on the part, unit RMS radius). guess: an optional (axis (3,), pivot (3,) or
    None, amount) start. Returns (vectors (H, 3), pivots (H, 3), cost (H,), score (H,)): the fitted
    starts, their trimmed Chamfer distance, and the cost plus the attachment prior (revolute).
    """
    vector, pivot = (x.detach().clone() for x in _starts(kind, source, target, guess))
    params = [vector.requires_grad_(True)] + ([pivot.requires_grad_(True)] if kind == "revolute" else [])
    opt = torch.optim.Adam(params, lr=lr)
    for _ in range(steps):
        loss = trimmed_chamfer(move(kind, vector, pivot, source), target, trim).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        vector, pivot = vector.detach(), pivot.detach()
        cost = trimmed_chamfer(move(kind, vector, pivot, source), target, trim)
        score = cost
        if kind == "revolute":
            axes = vector / vector.norm(dim=-1, keepdim=True).clamp_min(1e-9)
            score = (cost + ATTACH_WEIGHT * axis_distance(torch.cat([source, target]), pivot, axes)
                     + ANGLE_WEIGHT * vector.norm(dim=-1))
    return vector, pivot, cost, score


def fit_template(kind: str, part0: Tensor, part1: Tensor, cloud0: Tensor,
                 guess: tuple[Tensor, Tensor | None, float] | None = None, steps: int = 40,
                 points: int = FIT_POINTS) -> JointFit:
    """The joint of one template (`revolute` or `prismatic`) that moves the part from its initial to
    its final placement, world frame.

    part0 (N, 3), part1 (K, 3): the segmented part in the initial and final clouds (part1 must not be
    empty); cloud0 (·, 3): the whole initial cloud. guess: an optional start (world axis (3,), pivot
    (3,) or None, amount), e.g. the network's estimate. `points` of each cloud are used.
    """
    if len(part1) == 0:
        raise ValueError("fitting a joint needs the part's final points (part1 is empty)")
    backward = len(part0) < max(MIN_INITIAL_POINTS, MIN_INITIAL_FRACTION * len(part1))
    source, target, trim = (part1, cloud0, HIDDEN_TRIM) if backward else (part0, part1, TRIM)
    centre = source.mean(0)
    scale = rms_radius(source[None], centre[None])[0].clamp_min(1e-3)
    source_n = subsample(((source - centre) / scale)[None], points)[0]
    target_n = subsample(((target - centre) / scale)[None], points)[0]
    if guess is not None:  # into normalized coordinates, and inverted for the backward fit
        axis, pivot, amount = guess
        guess = ((-1.0 if backward else 1.0) * axis, None if pivot is None else (pivot - centre) / scale,
                 amount / float(scale) if kind == "prismatic" else amount)
    vector, pivot, cost, score = fit_motion(kind, source_n, target_n, trim, guess, steps)
    i = int(score.argmin())
    v = -vector[i] if backward else vector[i]  # the backward fit found the inverse motion
    amount = float(v.norm())
    axis = v / max(amount, 1e-9)
    world_pivot = None
    if kind == "revolute":
        q = pivot[i] - (pivot[i] * axis).sum() * axis  # the axis point nearest the part's centre
        world_pivot = centre + scale * q
    else:
        amount *= float(scale)
    return JointFit(kind, axis, world_pivot, amount, float(cost[i] * scale), backward)


def fit_joint(part0: Tensor, part1: Tensor, cloud0: Tensor,
              guesses: dict[str, tuple[Tensor, Tensor | None, float]] | None = None, steps: int = 40
              ) -> tuple[JointFit, dict[str, JointFit]]:
    """Both templates fitted (`fit_template`, guesses per template name) and the better one:
    (best, {kind: fit}). The lower cost wins; prismatic wins ties (module docstring)."""
    fits = {kind: fit_template(kind, part0, part1, cloud0, (guesses or {}).get(kind), steps)
            for kind in ("revolute", "prismatic")}
    best = fits["revolute"] if fits["revolute"].cost < fits["prismatic"].cost else fits["prismatic"]
    return best, fits
