"""The kinematic AOT from the part's two placements: fit a revolute and a prismatic joint, keep the better.

Each template is fitted by Adam from many starts at once (`fit_motion`): the network's estimate, and
each principal axis of the swept points and each world axis with both signs, at a few angles or
distances. A revolute fit that ends near its largest start angle goes on turning about its axis
(`_continue_turn`: a bucket handle swings further than the starts reach). The objective is a
trimmed directed Chamfer distance (`trimmed_chamfer`):
- normally from the part's initial points, moved, to its final points. Only that direction: the final
  view also shows surfaces the initial one could not (a door's inner face, a drawer's sides);
- but when the part hid most of its own initial placement (a drawer pulled towards the camera covers
  where its front was, so segmentation finds few initial points, `segment.py`), from its final points,
  moved back, to the whole initial cloud (where its front still is), ignoring the half that lands
  hidden inside the object (`HIDDEN_TRIM`).
  That Chamfer still chooses the template, but it places a drawer badly: most of a drawer's visible
  final surface (its inside, its sides) must land hidden inside the object, so the kept half holds
  hidden points too, and a slide that parks them near some observed surface beats the true one
  (measured on the table's drawers: 20-50 degree axis errors). With the camera position, the
  prismatic motion is then re-fitted to the view instead (`fit_hidden_translation`): the shortest
  translation back after which no part point lies in space the initial view saw as empty, and a
  fifth of them touch the surface it saw (a drawer's front is flush with the cabinet's). A revolute
  joint that wins the backward Chamfer must then also hide the part in that view better than the
  slide, both fitted to the view (`VIEW_EVIDENCE`): drawers beat the Chamfer margin by turning 90
  degrees into the cabinet, but turned into it they hide no better than they slide. That evidence
  is asked only of a part the view resolves (`VIEW_RESOLVED_RADII`): a switch's toggle a few of the
  view's spacings across hides as well turned as slid, whatever its motion. A slide chosen
  so still gives way to a turn that the forward fit of the few initial points segmentation kept
  makes decisive (`FORWARD_EVIDENCE`): a door swung towards the camera covers where it was, and
  turned back it hides no better than slid back, but its still-seen strip only turns onto it.
- In the forward fit with the camera position, the templates are compared by the Chamfer cost plus
  how far the part's final points, moved back by the joint, stand where the initial view saw empty
  space (`JointFit.view_cost`): a slide can carry a bucket handle's visible arc onto its final
  one, but then the rest of the final handle, moved back, floats where the initial view saw none.
  The Chamfer alone cannot see that: it only asks where the initial points go, and a turn of more
  than a right angle takes most of them out of the final view (their face turns away).
  With the final cloud too, the cost also adds the same test the other way: the part's initial
  points moved forward by the joint must not stand where the final view saw empty space. A slide
  that carries a door's seen strip onto its swung-out face leaves the rest of the door floating in
  front of it; the true turn lands every initial point on the final surface (measured on three
  env-rendered true motions: 0 mm).

Priors choose:
- attachment (`ATTACH_WEIGHT`) and minimal motion (`ANGLE_WEIGHT`) rank the revolute starts: a part
  turns about an axis that touches it (a hinge edge, a knob's centre, a handle's ends), by no more
  than it must. Without them a flat part is ambiguous: rotating a door the other way by
  (angle - pi) about an axis off the door lands its face on the same plane, and so do half-turns
  about axes through the door.
- Occam (`fit_joint`): the templates compare by cost, and prismatic wins ties, since a revolute
  joint of large radius can mimic a translation but not the reverse. In the backward fit, which
  ignores half the points, the revolute joint's two extra degrees of freedom (the pivot) buy a lower
  cost on any part, so there it must beat the prismatic cost by a margin (`BACKWARD_REVOLUTE_MARGIN`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from scipy.spatial import cKDTree
from torch import Tensor

from agents.aotnet.data import axis_angle_matrix
from agents.aotnet.encoder import subsample
from agents.aotnet.model import rms_radius
from agents.aotnet.parallel import both
from agents.aotnet.segment import distinct_points, median_kth_distance, view_coordinates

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
TRANSLATION_WEIGHT = 0.02
"""Weight of the translation's length (in part radii) in the prismatic fits' losses and choices: the
smaller motion wins among equally good fits. It matters in `fit_hidden_translation`, where every
slide that hides the part is equally good, and the shortest is along the surface's normal; in the
Chamfer fit it barely moved the drawers (their cost valley is not flat), and it is kept there for
the same tie-break."""
REVOLUTE_ANGLES = (0.3, 0.6, 1.2, 1.8)
"""Start angles (rad) of the revolute fit. Larger starts find the flat parts' symmetric flips (a
rotation by about pi through the part that lands a door on its own final plane, a faucet lever's
half-turn about another axis). Larger true angles (a bucket handle's 130-170 degrees) are not
reached by the descent from these: it stops near 1.8 (`_continue_turn` goes on from there)."""
TURN_EXTENSIONS = (0.5, 1.0, 1.5)
"""Angles (rad) past the best revolute fit at which `_continue_turn` starts again, about its axis."""
TURN_CONTINUE_FRACTION = 0.9
"""`_continue_turn` runs when the best fit turned at least this fraction of the largest start angle."""
BACKWARD_REVOLUTE_MARGIN = 0.75
"""In the backward fit, revolute wins only below this fraction of the prismatic cost. Set on the
procedural train split's 12 backward fits (revolute/prismatic cost ratios: drawers 0.55-1.39, 5 of 8
under 1.0; a window 0.60, a bucket handle 0.94): 0.75 gets 10 of 12 right, 1.0 got 7. Drawers and
doors overlap near 0.55-0.77, so a ratio alone cannot settle every case."""
FIT_POINTS = 192
"""Points of each cloud used by the fit."""
FIT_STEPS = 20
"""Adam steps of the Chamfer fit. With FIT_POINTS, the fit's cost: on three sets of dumped env clouds
(68 train, 85 test, 27 dev instances) 192 points and 20 steps gave the joint types and median axis
and pivot errors of 384 points and 40 steps (within one type per set) in half the call
(docs/aotnet.md, "Where perception time goes")."""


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
    view_cost: float = 0.0
    """A forward fit with the camera position: how far, on average, the part's final points moved
    back by this joint stand where the initial view saw empty space, plus (given the final cloud) its
    initial points moved forward where the final view saw empty space, m (`HiddenView.moved_violation_m`)."""
    unturned: "JointFit | None" = None
    """For a revolute fit chosen among `_continue_turn`'s further turns: the best of the others (what
    `fit_joint` falls back on when the further turn does not beat the slide by its margin); else None."""

    @property
    def turned_further(self) -> bool:
        """Whether this revolute fit is one of `_continue_turn`'s, past the start angles."""
        return self.unturned is not None

    @property
    def decision_cost(self) -> float:
        """What the templates are compared by (`fit_joint`): the Chamfer cost plus the view cost, m."""
        return self.cost + self.view_cost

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
    min over all pairs at O(N) backward cost), by a k-d tree: exact, where float32 `cdist`'s
    matrix-product form is not, and about 2x faster than the (H, N, M) distances (H = 8 and 49,
    N = M = 384)."""
    with torch.no_grad():
        query = a.detach().reshape(-1, 3).double().numpy()
        nearest = torch.as_tensor(cKDTree(b.detach().double().numpy()).query(query)[1]).reshape(a.shape[:-1])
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


PRUNE_AFTER = 2
"""Adam steps after which a multi-start fit keeps only its KEEP_STARTS best starts (`descend_starts`).
Was 3 until session 35: on 370 dumped env perceptions (the table's 85, the seed-100 170, the train
split's 85, the dev 30) 2 kept the same starts, so the same joints, masks and geometry, but for the
losing template's cost in 3 (no decision flipped), and the median call ran 5-15% faster; 1 moved
a window's axis 10 -> 36 degrees. On a wider draw of 510 a few fits moved, no joint type
(docs/aotnet.md, "Where perception time goes")."""
KEEP_STARTS = 8
"""Starts a multi-start fit descends after PRUNE_AFTER steps. On the procedural train split's 68
instances (session 14), pruning 49 revolute / 26 prismatic starts (the network's guess included) to
8 after 3 of 40 steps left every joint type and every axis but two already wrong ones (> 50 degrees
off) as without pruning; pruning after 1 step, or to 5 starts, flipped a type (docs/aotnet.md)."""
ADAM_BETAS, ADAM_EPS = (0.9, 0.999), 1e-8
"""torch.optim.Adam's defaults."""


@torch.enable_grad()  # a descent, also when called under no_grad (a torchrl collector)
def descend_starts(params: list[Tensor], loss: Callable[[list[Tensor]], Tensor],
                   rank: Callable[[list[Tensor]], Tensor], steps: int, lr: float,
                   prune_after: int = PRUNE_AFTER, keep: int = KEEP_STARTS) -> list[Tensor]:
    """Adam on H independent starts: params, tensors (H, ...) whose row h is start h; loss(params) and
    rank(params) give (H,) (the loss is descended; the rank, lower is better, chooses the starts to
    keep). After `prune_after` steps only the `keep` best starts go on, with their Adam state, so a
    kept start follows the path it would have followed alone (the same arithmetic as
    torch.optim.Adam), at a fraction of the cost. Returns the final params (K, ...), detached."""
    params = [x.detach().clone() for x in params]
    first = [torch.zeros_like(x) for x in params]  # Adam's moment estimates
    second = [torch.zeros_like(x) for x in params]
    b1, b2 = ADAM_BETAS
    for step in range(1, steps + 1):
        if step == prune_after + 1 and len(params[0]) > keep:
            with torch.no_grad():
                best = rank(params).topk(keep, largest=False).indices
            params, first, second = ([x[best] for x in xs] for xs in (params, first, second))
        for x in params:
            x.requires_grad_(True)
        grads = torch.autograd.grad(loss(params).sum(), params, allow_unused=True)
        with torch.no_grad():
            for x, g, m, v in zip(params, grads, first, second):
                x.requires_grad_(False)
                if g is None:  # a param the loss ignores (a prismatic fit's pivots) stays put
                    continue
                m.lerp_(g, 1 - b1)
                v.mul_(b2).addcmul_(g, g, value=1 - b2)
                denom = (v.sqrt() / (1 - b2 ** step) ** 0.5).add_(ADAM_EPS)  # torch.optim.Adam's order
                x.addcdiv_(m, denom, value=-lr / (1 - b1 ** step))
    return params


@torch.no_grad()
def _score(kind: str, vector: Tensor, pivot: Tensor, source: Tensor, target: Tensor, trim: float
           ) -> tuple[Tensor, Tensor]:
    """(cost (H,), score (H,)): each start's trimmed Chamfer, and that plus the priors that rank the
    starts (attachment and angle for revolute, length for prismatic; module docstring)."""
    cost = trimmed_chamfer(move(kind, vector, pivot, source), target, trim)
    if kind == "revolute":
        axes = vector / vector.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        score = (cost + ATTACH_WEIGHT * axis_distance(torch.cat([source, target]), pivot, axes)
                 + ANGLE_WEIGHT * vector.norm(dim=-1))
    else:
        score = cost + TRANSLATION_WEIGHT * vector.norm(dim=-1)
    return cost, score


def _continue_turn(vector: Tensor, pivot: Tensor, cost: Tensor, score: Tensor, source: Tensor, target: Tensor,
                   trim: float, loss: Callable[[list[Tensor]], Tensor], rank: Callable[[list[Tensor]], Tensor],
                   steps: int, lr: float) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The revolute fit's kept starts (vectors (K, 3), pivots (K, 3), with their `_score` cost (K,) and
    score (K,)), plus fits that turn further about the best one's axis when it stopped near the
    largest start angle (`TURN_CONTINUE_FRACTION`): restarted `TURN_EXTENSIONS` past its angle, with
    pivots from the centroids, and kept only where their trimmed Chamfer is lower than the best
    fit's. A bucket handle that swings 2.3-2.9 rad came out at 1.8-1.9, its pivot 4-10 cm off.
    Only the best axis is followed, and only to a better fit: larger starts in every direction
    found half-turn flips (`REVOLUTE_ANGLES`), and a further turn that is only as good trades the
    Chamfer for the attachment prior (a faucet's lever turned 3 rad).
    Returns the same five for the K' rows kept, the last (K',) bool: the row is a further turn."""
    best = int(score.argmin())
    angle = vector[best].norm()
    none_further = torch.zeros(len(vector), dtype=torch.bool)
    if angle < TURN_CONTINUE_FRACTION * max(REVOLUTE_ANGLES):
        return vector, pivot, cost, score, none_further
    axis = vector[best] / angle.clamp_min(1e-9)
    angles = angle + torch.tensor(TURN_EXTENSIONS, dtype=vector.dtype)  # (E,)
    further = axis[None] * angles[:, None]  # (E, 3)
    further_pivot = pivot_from_centroids(axis[None].expand_as(further), angles, source.mean(0), target.mean(0))
    further, further_pivot = descend_starts([further, further_pivot], loss, rank, steps, lr)
    further_cost, further_score = _score("revolute", further, further_pivot, source, target, trim)
    better = further_cost < cost[best]
    return (torch.cat([vector, further[better]]), torch.cat([pivot, further_pivot[better]]),
            torch.cat([cost, further_cost[better]]), torch.cat([score, further_score[better]]),
            torch.cat([none_further, torch.ones(int(better.sum()), dtype=torch.bool)]))


def fit_motion(kind: str, source: Tensor, target: Tensor, trim: float,
               guess: tuple[Tensor, Tensor | None, float] | None = None, steps: int = FIT_STEPS, lr: float = 0.02
               ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Fit the starts of one template moving source (N, 3) onto target (M, 3), both in normalized
    coordinates (centred on the part, unit RMS radius), by `descend_starts` on each start's trimmed
    Chamfer (+ the prismatic length prior); a revolute fit then turns further (`_continue_turn`).
    guess: an optional (axis (3,), pivot (3,) or None, amount) start. Returns (vectors (K, 3), pivots
    (K, 3), cost (K,), score (K,), further (K,) bool) of the kept starts: their trimmed Chamfer
    distance, the cost plus the priors, and whether they are `_continue_turn`'s further turns.
    """
    def loss(p: list[Tensor]) -> Tensor:
        cost = trimmed_chamfer(move(kind, p[0], p[1], source), target, trim)
        return cost + TRANSLATION_WEIGHT * p[0].norm(dim=-1) if kind == "prismatic" else cost

    def rank(p: list[Tensor]) -> Tensor:
        return _score(kind, p[0], p[1], source, target, trim)[1]

    vector, pivot = descend_starts(list(_starts(kind, source, target, guess)), loss, rank, steps, lr)
    cost, score = _score(kind, vector, pivot, source, target, trim)
    if kind == "revolute":
        return _continue_turn(vector, pivot, cost, score, source, target, trim, loss, rank, steps, lr)
    return vector, pivot, cost, score, torch.zeros(len(vector), dtype=torch.bool)


HIDDEN_FIT_DISTANCES = (0.5, 1.0, 2.0, 3.0)
"""Start distances of `fit_hidden_translation`, in part radii, along each principal and world axis."""
HIDDEN_FIT_STEPS = 150
"""Adam steps of `fit_hidden_translation` (60 left several drawers 10-25 degrees off; measured)."""
HIDDEN_FIT_POINTS = 384
"""The part's points in `fit_hidden_translation` (with FIT_POINTS' 192, a box pulled out of a wall
came back 39 degrees off: `test_the_hidden_translation_puts_the_box_back_flush_with_the_wall`)."""
HIDDEN_CONTACT = 0.2
"""Fraction of the part's points that must touch the surface that hid it (`ViewDepth.hidden_fit_cost`)."""
HIDDEN_FIT_TARGET_POINTS = 1024
"""Points of the initial cloud that make its depth map (`ViewDepth`)."""


@dataclass
class ViewDepth:
    """The surface a camera saw, as a depth map over perspective ray coordinates (`segment.view_coordinates`):
    per cell the nearest depth seen within the ray matching radius of it (`build`), or inf where the
    view saw nothing, and for every cell the centre of the nearest cell that saw something."""

    eye: Tensor
    forward: Tensor
    origin: Tensor
    """(2,) ray coordinates of cell (0, 0)'s corner."""
    cell: float
    depth: Tensor
    """(X, Y) nearest depth seen (inf: nothing)."""
    nearest_seen: Tensor
    """(X, Y, 2) ray coordinates of the nearest cell's centre that saw something."""
    depth_tolerance: float

    @classmethod
    def build(cls, surface: Tensor, eye: Tensor, k: int = 4, ray_factor: float = 2.0) -> "ViewDepth":
        """From the view's points surface (S, 3) and camera position eye (3,). Rays match within
        `ray_factor` times the median ray spacing to the k-th neighbour; the depth tolerance is the
        points' k-th neighbour spacing (as in `segment.surface_gap`). Repeated points count once (a
        render with fewer pixels than the cloud's size is resampled with repeats, and a point
        repeated k times is its own k-th neighbour: spacing 0, and a grid of 1e-6 cells)."""
        from scipy.ndimage import distance_transform_edt

        surface = distinct_points(surface)[0]

        forward = surface.mean(0) - eye
        forward = forward / forward.norm().clamp_min(1e-9)
        rays, depth = view_coordinates(surface, eye, forward)
        tolerance = ray_factor * median_kth_distance(rays, k + 1)  # (k + 1: the point itself comes first)
        depth_tol = median_kth_distance(surface, k + 1)
        cell = max(tolerance / 2, 1e-6)
        origin = rays.min(0).values - 2 * tolerance
        size = ((rays.max(0).values + 2 * tolerance - origin) / cell).ceil().long() + 1
        ij = ((rays - origin) / cell).floor().long()
        flat = torch.full((int(size[0] * size[1]),), float("inf"))
        flat.scatter_reduce_(0, ij[:, 0] * size[1] + ij[:, 1], depth, reduce="amin")
        grid = flat.reshape(int(size[0]), int(size[1]))
        reach = int(round(tolerance / cell))  # a min-filter over the matching radius
        big = torch.where(torch.isfinite(grid), grid, torch.tensor(1e9))
        grid = -torch.nn.functional.max_pool2d(-big[None, None], 2 * reach + 1, 1, reach)[0, 0]
        grid = torch.where(grid >= 1e9, torch.tensor(float("inf")), grid)
        _, index = distance_transform_edt(~torch.isfinite(grid).numpy(), return_indices=True)
        nearest = origin + (torch.as_tensor(index, dtype=torch.float32).permute(1, 2, 0) + 0.5) * cell
        return cls(eye, forward, origin, cell, grid, nearest, depth_tol)

    def gap(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """How each of points (..., 3) lies against the seen surface along its ray (m): (in front, off),
        both (...,). `in front`: seen depth minus the point's depth (negative behind the surface), nan on
        a ray that saw nothing; `off`: for those, the offset from the nearest ray that saw something,
        at the point's depth, else 0. In the units of the points."""
        shape = points.shape[:-1]
        rays, depth = view_coordinates(points.reshape(-1, 3), self.eye, self.forward)
        with torch.no_grad():
            ij = ((rays - self.origin) / self.cell).floor().long()
            ij = torch.stack([ij[:, 0].clamp(0, self.depth.shape[0] - 1), ij[:, 1].clamp(0, self.depth.shape[1] - 1)], -1)
            seen = self.depth[ij[:, 0], ij[:, 1]]
            to = self.nearest_seen[ij[:, 0], ij[:, 1]]
        hit = torch.isfinite(seen)
        ahead = torch.where(hit, torch.where(hit, seen, depth) - depth, torch.tensor(float("nan")))
        off = torch.where(hit, torch.zeros_like(depth), ((rays - to).pow(2).sum(-1).add(1e-12).sqrt() + self.cell) * depth.abs())
        return ahead.reshape(shape), off.reshape(shape)

    def free_space_violation(self, points: Tensor) -> Tensor:
        """(..., P) how far each of points (..., P, 3) stands where the view saw empty space: in front
        of the seen surface beyond `depth_tolerance`, or off it (`gap`)."""
        return self._violation(*self.gap(points))

    def _violation(self, ahead: Tensor, off: Tensor) -> Tensor:
        return torch.relu(torch.nan_to_num(ahead, nan=0.0) - self.depth_tolerance) + off

    def hidden_fit_cost(self, points: Tensor, contact: float) -> Tensor:
        """(H,) the cost of a placement of a part's points (H, P, 3) that the view may have hidden: the
        mean of their `free_space_violation`, plus the mean depth gap of the `contact` fraction of
        them nearest the surface (a hidden part still touches what hides it: a drawer's front is
        flush with the cabinet's)."""
        ahead, off = self.gap(points)
        violation = self._violation(ahead, off)
        touch = torch.where(torch.isnan(ahead), off, torch.nan_to_num(ahead, nan=0.0).abs())  # no nan in any branch's gradient
        keep = max(1, int(round(contact * points.shape[-2])))
        return violation.mean(-1) + touch.topk(keep, dim=-1, largest=False).values.mean(-1)


VIEW_EVIDENCE = 0.25
"""In a backward fit with the camera position, the revolute template that won by Chamfer must also
hide the part in the initial view better than the slide does (`hidden_rotation_cost` against
`fit_hidden_translation`'s cost) by this fraction of the view's depth tolerance (its point spacing),
else the slide wins: a difference below the spacing is no evidence, and the revolute's two extra
degrees of freedom buy a lower cost on any part. Set on 44 backward fits of three train-split dumps
(seeds 0-3, 10-15, 20-25): the true revolutes' margins were 0.35-0.44 tolerances (and a faucet's
18), those of the drawers that beat the Chamfer margin -0.6-0.14; one window's 0.05 is lost.
Errors 5 -> 2 of 44 (docs/aotnet.md)."""


VIEW_RESOLVED_RADII = 3.0
"""A backward fit's view evidence (`VIEW_EVIDENCE`) is asked only of a part whose RMS radius spans at
least this many of the view's depth tolerances (its point spacing, `HiddenView.resolves`). On a
smaller part the view cannot tell a turn from a slide (both hide it within a tolerance), so the
Chamfer margin decides. On the backward fits of five dumps (the table's 85, the seed-100 170, the
train split's 85, the dev 30 and every ToggleSwitch instance; docs/aotnet.md, session 33) the small
parts (switch toggles and slides, a dev microwave part) spanned 0.5-2.9 tolerances, their view
margins within 0.5 tolerances of none but three; drawers, lids, doors and windows 4.0-10.2."""


@dataclass
class HiddenView:
    """A part's points in one placement against the view of the other: normally the part's final
    points against the initial view (a part that hid its own initial placement, and the forward
    fit's view cost), or its initial points against the final view (the forward fit's view cost
    ahead). The points centred on their mean, in units of their RMS radius and resampled, and the
    view's depth map in the same coordinates."""

    centre: Tensor
    """(3,) world."""
    scale: float
    """m per unit."""
    source: Tensor
    """(HIDDEN_FIT_POINTS, 3) the part's points, normalized."""
    view: ViewDepth

    @classmethod
    def build(cls, part: Tensor, cloud: Tensor, eye: Tensor) -> "HiddenView":
        """From the part's points in one placement part (K, 3), the whole cloud of the other
        placement cloud (N, 3) and the camera position eye (3,), world frame."""
        part, cloud, eye = part.float(), cloud.float(), eye.float()
        centre = part.mean(0)
        scale = float(rms_radius(part[None], centre[None])[0].clamp_min(1e-3))
        source = subsample(((part - centre) / scale)[None], HIDDEN_FIT_POINTS)[0]
        view = ViewDepth.build(subsample(((cloud - centre) / scale)[None], HIDDEN_FIT_TARGET_POINTS)[0],
                               (eye - centre) / scale)
        return cls(centre, scale, source, view)

    def cost(self, moved: Tensor) -> Tensor:
        """(H,) `ViewDepth.hidden_fit_cost` of H placements moved (H, P, 3) of `source`, normalized units."""
        return self.view.hidden_fit_cost(moved, HIDDEN_CONTACT)

    def moved_violation_m(self, fit: "JointFit", amount: float) -> float:
        """The mean `ViewDepth.free_space_violation` of the part's points moved by `amount` along `fit`
        (world frame; negative moves back), m: a part stood nowhere either view saw empty space."""
        moved = fit.move(self.source * self.scale + self.centre, amount)
        return float(self.view.free_space_violation((moved - self.centre) / self.scale).mean()) * self.scale

    @property
    def tolerance_m(self) -> float:
        """The view's depth tolerance (its points' spacing), m."""
        return self.view.depth_tolerance * self.scale

    @property
    def resolves(self) -> bool:
        """Whether the part spans enough of the view's spacings for its view evidence to count
        (`VIEW_RESOLVED_RADII`)."""
        return self.scale >= VIEW_RESOLVED_RADII * self.tolerance_m


@torch.enable_grad()
def fit_hidden_translation(hidden: HiddenView, guess: Tensor | None = None, steps: int = HIDDEN_FIT_STEPS,
                           lr: float = 0.02) -> tuple[Tensor, float, float]:
    """The prismatic motion of a part that hid its own initial placement, from the view: the shortest
    translation t such that the part's final points, moved back by t, lie nowhere the initial view
    saw as empty, with a fifth of them touching the surface it saw (`HiddenView.cost`), world frame.
    Minimizes that cost + TRANSLATION_WEIGHT |t| (in part radii) from starts along the part's
    principal and the world axes plus `guess` (3,), a world translation (e.g. the Chamfer fit's).
    Returns (unit direction (3,), amount m, cost m)."""
    basis = torch.cat([principal_axes(hidden.source), torch.eye(3)])
    starts = torch.cat([torch.cat([basis, -basis]) * d for d in HIDDEN_FIT_DISTANCES])
    if guess is not None:
        starts = torch.cat([(guess.float() / hidden.scale)[None], starts])

    def score(v: Tensor) -> tuple[Tensor, Tensor]:
        cost = hidden.cost(hidden.source[None] + v[:, None])
        return cost, cost + TRANSLATION_WEIGHT * v.norm(dim=-1)

    objective = lambda p: score(p[0])[1]
    [vector] = descend_starts([-starts], objective, objective, steps, lr)  # the fit moves the final points back
    with torch.no_grad():
        cost, total = score(vector)
        i = int(total.argmin())
        t = -vector[i]
    amount = float(t.norm())
    return t / max(amount, 1e-9), amount * hidden.scale, float(cost[i]) * hidden.scale


@torch.enable_grad()
def hidden_rotation_cost(hidden: HiddenView, fit: "JointFit", steps: int = HIDDEN_FIT_STEPS, lr: float = 0.02
                         ) -> float:
    """How well the revolute motion of `fit` (world frame), descended from there on the same view cost
    as `fit_hidden_translation` (+ the ANGLE_WEIGHT prior), hides the part in the initial view: the
    cost, m. The comparison with the slide's cost is fair only when both are fitted to it."""
    vector = -(fit.axis * fit.amount).float()[None]  # moves the final points back
    pivot = ((fit.pivot.float() - hidden.centre) / hidden.scale)[None]

    def score(p: list[Tensor]) -> tuple[Tensor, Tensor]:
        cost = hidden.cost(move("revolute", p[0], p[1], hidden.source))
        return cost, cost + ANGLE_WEIGHT * p[0].norm(dim=-1)

    objective = lambda p: score(p)[1]
    vector, pivot = descend_starts([vector, pivot], objective, objective, steps, lr)
    with torch.no_grad():
        return float(score([vector, pivot])[0][0]) * hidden.scale


def fit_template(kind: str, part0: Tensor, part1: Tensor, cloud0: Tensor,
                 guess: tuple[Tensor, Tensor | None, float] | None = None, steps: int = FIT_STEPS,
                 points: int = FIT_POINTS, backward: bool | None = None) -> JointFit:
    """The joint of one template (`revolute` or `prismatic`) that moves the part from its initial to
    its final placement, world frame.

    part0 (N, 3), part1 (K, 3): the segmented part in the initial and final clouds (part1 must not be
    empty); cloud0 (·, 3): the whole initial cloud. guess: an optional start (world axis (3,), pivot
    (3,) or None, amount), e.g. the network's estimate. `points` of each cloud are used. `backward`:
    fit from the final points back to cloud0; by default when part0 is short of MIN_INITIAL_POINTS
    or MIN_INITIAL_FRACTION of part1.
    """
    if len(part1) == 0:
        raise ValueError("fitting a joint needs the part's final points (part1 is empty)")
    if backward is None:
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
    vector, pivot, cost, score, further = fit_motion(kind, source_n, target_n, trim, guess, steps)

    def world_fit(i: int) -> JointFit:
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

    i = int(score.argmin())
    if not further[i]:
        return world_fit(i)
    unturned = int(torch.where(further, torch.inf, score).argmin())
    return replace(world_fit(i), unturned=world_fit(unturned))


def fit_templates(part0: Tensor, part1: Tensor, cloud0: Tensor,
                  guesses: dict[str, tuple[Tensor, Tensor | None, float]] | None = None, steps: int = FIT_STEPS,
                  backward: bool | None = None) -> dict[str, JointFit]:
    """`fit_template` of both templates (arguments as there; guesses per template name): {kind: fit},
    side by side (`parallel.both`)."""
    def fit(kind: str) -> Callable[[], JointFit]:
        return lambda: fit_template(kind, part0, part1, cloud0, (guesses or {}).get(kind), steps, backward=backward)

    revolute, prismatic = both(fit("revolute"), fit("prismatic"))
    return {"revolute": revolute, "prismatic": prismatic}


def _viewed(fit: JointFit | None, hidden: HiddenView, ahead: HiddenView | None = None) -> JointFit | None:
    """A forward fit (and its `unturned` one) with its `view_cost`: the part's final points moved back
    against the initial view (`hidden`), plus, given `ahead`, its initial points moved forward
    against the final view."""
    if fit is None:
        return None
    cost = hidden.moved_violation_m(fit, -fit.amount)
    if ahead is not None:
        cost += ahead.moved_violation_m(fit, fit.amount)
    return replace(fit, view_cost=cost, unturned=_viewed(fit.unturned, hidden, ahead))


def fit_joint(part0: Tensor, part1: Tensor, cloud0: Tensor,
              guesses: dict[str, tuple[Tensor, Tensor | None, float]] | None = None, steps: int = FIT_STEPS,
              eye: Tensor | None = None, cloud1: Tensor | None = None) -> tuple[JointFit, dict[str, JointFit]]:
    """Both templates fitted (`fit_template`, guesses per template name) and the better one: (best,
    {kind: fit}). The lower cost wins; prismatic wins ties, and in the backward fit anything short of
    `BACKWARD_REVOLUTE_MARGIN` (module docstring; also a revolute fit that turned past the start
    angles, `_continue_turn`, else its `unturned` fit stands for revolute). With the camera position
    eye (3,), a forward fit's cost adds its `view_cost` (the final part moved back must not stand in
    the initial view's empty space, nor, given the final cloud cloud1 (M, 3), the initial part moved
    forward in the final view's); a backward prismatic joint is re-fitted to the view
    (`fit_hidden_translation`; its Chamfer cost is kept), and a backward revolute winner must also
    hide the part in that view better than the slide, by `VIEW_EVIDENCE` (`hidden_rotation_cost`),
    where the view resolves the part (`HiddenView.resolves`), or the slide wins, unless the forward
    fit of part0's points makes a turn decisive (`FORWARD_EVIDENCE`)."""
    fits = fit_templates(part0, part1, cloud0, guesses, steps)
    hidden = HiddenView.build(part1, cloud0, eye) if eye is not None else None
    if hidden is not None and not fits["prismatic"].backward:
        ahead = HiddenView.build(part0, cloud1, eye) if cloud1 is not None else None
        fits = {kind: _viewed(f, hidden, ahead) for kind, f in fits.items()}
    prismatic = fits["prismatic"]

    def beats_slide(r: JointFit) -> bool:
        # A turn past the start angles had more ways to fit (a half-turn lands a tray's back on its
        # front), like the backward fit's ignored half: it needs the same margin.
        margin = BACKWARD_REVOLUTE_MARGIN if r.backward or r.turned_further else 1.0
        return r.decision_cost < margin * prismatic.decision_cost

    if fits["revolute"].turned_further and not beats_slide(fits["revolute"]):
        fits["revolute"] = fits["revolute"].unturned
    revolute = fits["revolute"]
    best = revolute if beats_slide(revolute) else prismatic
    if hidden is not None and prismatic.backward:
        ask_view = best is revolute and hidden.resolves  # only then does the turn's view cost decide
        (axis, amount, slide_cost), turn_cost = both(
            lambda: fit_hidden_translation(hidden, prismatic.axis * prismatic.amount),
            lambda: hidden_rotation_cost(hidden, revolute) if ask_view else None)
        fits["prismatic"] = replace(prismatic, axis=axis.to(prismatic.axis.dtype), amount=amount)
        turn_stands = best is revolute and (not ask_view or slide_cost - turn_cost > VIEW_EVIDENCE * hidden.tolerance_m)
        best = revolute if turn_stands else fits["prismatic"]
        if best.kind == "prismatic" and len(part0) >= MIN_INITIAL_POINTS:
            turn = _decisive_forward_turn(part0, part1, cloud0, guesses, steps, hidden)
            if turn is not None:
                best = fits["revolute"] = turn
    return best, fits


FORWARD_EVIDENCE = 0.25
"""A backward fit's slide gives way to a revolute joint when the forward fit on the few initial part
points segmentation kept explains them at under this fraction of the slide's forward cost (Chamfer
plus view cost, `_decisive_forward_turn`). Set on the procedural train split's 16 backward fits: the
forward ratio of its drawers, lids and switches was 0.49 and up, of its one window 0.12 (with 19
points, under MIN_INITIAL_POINTS). On the three test dumps' 55 backward fits (docs/aotnet.md) the
slides' lowest was 0.41 (0.34 with 11 points), and a double door's leaf swung towards the camera,
which the backward fits took for a slide, 0.13."""


def _decisive_forward_turn(part0: Tensor, part1: Tensor, cloud0: Tensor, guesses: dict | None, steps: int,
                           hidden: HiddenView) -> JointFit | None:
    """The forward revolute fit of the part's initial points part0 (N, 3) onto its final ones part1
    (K, 3), when it beats the forward slide by `FORWARD_EVIDENCE` (both with their `view_cost`), else
    None. For a part that hid most of its own initial placement: a door swung towards the camera
    covers where it was, but the strip of it still seen turns onto the final door far better than it
    slides, where the backward fits (final points moved back onto the whole initial cloud, half of
    them ignored) tie."""
    fits = fit_templates(part0, part1, cloud0, guesses, steps, backward=False)
    revolute, slide = (_viewed(fits[kind], hidden) for kind in ("revolute", "prismatic"))
    # (The margin is stronger than BACKWARD_REVOLUTE_MARGIN, so it also covers a further turn.)
    return revolute if revolute.decision_cost < FORWARD_EVIDENCE * slide.decision_cost else None


LANDING_RANGE = (0.3, 1.3)
"""`land_motion` searches the motion amount between these fractions of the fitted one. Backward fits
came out 5-10% short; a forward slide's Chamfer comes out near the drawer's depth whatever its
travel (`land_motion`), so the true amount can be well under it."""
LANDING_STEP = 0.02
"""Fraction of the fitted amount between the amounts `land_motion` tries (the landing peak is about
two of the cloud's spacings wide, 5-10% of a drawer's travel)."""
LANDING_POINTS = 256
"""The part's final points `land_motion` moves back (a subsample)."""


def land_motion(fit: JointFit, part1: Tensor, cloud0: Tensor, spacing0: Tensor) -> JointFit:
    """A fit's motion amount re-chosen along its own axis (and pivot): the amount within
    LANDING_RANGE of the fitted one after which most of the part's final points part1 (K, 3), moved
    back, land on points of the initial cloud cloud0 (N, 3), each within that point's local spacing
    spacing0 (N,) m (`segment.local_spacing`). World frame; the fit is returned unchanged where no
    amount lands more points than the fitted one.

    Why: where the part hid its own initial placement, the backward fits judge a drawer's depth by
    the view's depth map, whose resolution is the cloud's spacing. On a large object that is a few
    cm (a 1.4 m table's 2048 points: 3 cm), and the slide came out 3-6 cm short of a dev table's
    0.74 m drawer. Then the final front, moved back, stood in front of the initial one, and its
    initial points were not recovered (`perceive.recover_initial_part`): 2-31 of 330-530. The
    front's final points, moved back, land on its initial ones only at the true amount, a peak
    about 2 spacings wide.

    A forward slide is biased the other way. A drawer's bottom and sides slide along themselves, so
    segmentation keeps only the stretch of them that each placement shows and the other does not:
    the back of the initial drawer, the front of the final one. Where the front's own initial points
    lie too near the pulled-out bottom to count as changed (a low drawer seen from above), those
    stretches are all the fit sees, and they lie about the drawer's depth apart whatever its travel
    (dev cabinet 45940: 0.55 m for 0.34 m). The landing tests the final points against the whole
    initial cloud, where the front still is, so it has no such bias. `perceive` lands backward and
    prismatic fits; landing forward revolute fits too moved procedural bucket handles' angles off."""
    source = subsample(part1[None], LANDING_POINTS)[0]
    lo, hi = LANDING_RANGE
    fractions = lo + LANDING_STEP * torch.arange(round((hi - lo) / LANDING_STEP) + 1)
    fitted = int((fractions - 1).abs().argmin())
    amounts = fit.amount * fractions
    back = torch.stack([fit.move(source, -float(a)) for a in amounts])  # (A, P, 3)
    distance, index = cKDTree(cloud0.double().numpy()).query(back.reshape(-1, 3).double().numpy())
    landed = (torch.as_tensor(distance) < spacing0.double()[torch.as_tensor(index)]).reshape(len(amounts), -1).sum(-1)
    best = int(landed.argmax())
    if landed[best] <= landed[fitted]:
        return fit
    return replace(fit, amount=float(amounts[best]))
