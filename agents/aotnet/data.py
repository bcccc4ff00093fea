"""Synthetic training data for AOTNet: partial-view renders of AOTs, streamed, never stored.

Everything comes from the AOT library's templates and renderer (through `aot_adapter`); AOTNet
never trains on a procedural or real object. Batch `i` of a stream is a pure function of
`(seed, i, rank)`, so a stream can restart at any batch (training resume) and be split over DDP
ranks without any state.

- Geometric batch: a template, its parameters and a pose are sampled, a single view of 2048 points
  is rendered, then noised, thinned, given outliers and leftover points of an adjacent static
  surface (segmentation of the moving part is imperfect on real scenes).
- Kinematic batch: one geometric instance rendered before and after a revolute or prismatic motion
  of random axis, pivot and amount, from the same camera; some pairs keep static distractor points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import torch
from torch import Tensor

from agents.aotnet import aot_adapter as aot

REVOLUTE, PRISMATIC = 0, 1
KINEMATIC_NAMES = ("revolute", "prismatic")


@dataclass
class DataConfig:
    points: int = 2048
    """Points per rendered cloud."""
    noise_std: float = 0.002
    """Std of the Gaussian noise added to every point, in metres."""
    dropout_max: float = 0.3
    """Up to this fraction of points is dropped (then the cloud is resampled back to `points`)."""
    outlier_max: float = 0.02
    """Up to this fraction of points is replaced by uniform outliers in the cloud's bounding box."""
    static_surface_prob: float = 0.5
    """Probability that a cloud keeps leftover points of an adjacent static surface."""
    static_surface_max: float = 0.2
    """Up to this fraction of the points then belongs to that static surface."""
    revolute_amount: tuple[float, float] = (0.3, 1.7)
    """Rotation range of a revolute motion, radians."""
    prismatic_amount: tuple[float, float] = (0.3, 1.5)
    """Translation range of a prismatic motion, in multiples of the instance's size."""
    pivot_offset_max: float = 1.0
    """The revolute axis passes at most this many sizes from the instance's centre."""


@dataclass
class GeometricBatch:
    cloud: Tensor
    """(B, P, 3) world-frame partial cloud."""
    template_id: Tensor
    """(B,) int64 index into `aot_adapter.geometric_names()`."""
    params: Tensor
    """(B, K) parameters, zero-padded to the largest template's K."""
    param_mask: Tensor
    """(B, K) bool, True where `params` is a real parameter."""
    pose: Tensor
    """(B, 4, 4) template -> world."""


@dataclass
class KinematicBatch:
    initial: Tensor
    """(B, P, 3) cloud before the motion."""
    final: Tensor
    """(B, P, 3) cloud after the motion (same camera)."""
    kind: Tensor
    """(B,) int64, REVOLUTE or PRISMATIC."""
    axis: Tensor
    """(B, 3) unit axis (revolute, right-handed positive opening) or direction (prismatic)."""
    pivot: Tensor
    """(B, 3) point of the axis closest to the initial cloud's centroid (zeros for prismatic)."""
    amount: Tensor
    """(B,) rotation (rad) or translation (m) of the motion."""
    template_id: Tensor
    """(B,) int64 geometric AOT of the moving instance."""
    params: Tensor
    """(B, K) its parameters, zero-padded."""
    pose: Tensor
    """(B, 4, 4) its initial pose, template -> world (the final one is `joint_motion(...) @ pose`)."""
    part_initial: Tensor
    """(B, P, 3) the moving instance's initial render before augmentation (where the moving points are)."""
    static_surface: Tensor
    """(B, P, 3) the static surface that leftover points of both clouds were drawn from."""


def max_params() -> int:
    """K: the largest parameter count over the geometric templates."""
    return max(aot.template(n).num_params for n in aot.geometric_names())


def random_rotation(batch: int, g: torch.Generator) -> Tensor:
    """(B, 3, 3) uniform random rotations (normalized Gaussian quaternions)."""
    q = torch.randn(batch, 4, generator=g)
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], -1).reshape(batch, 3, 3)


def axis_angle_matrix(axis: Tensor, angle: Tensor) -> Tensor:
    """Rodrigues: axis (B, 3) unit, angle (B,) -> (B, 3, 3)."""
    k = torch.zeros(axis.shape[0], 3, 3)
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(1, 2)
    s, c = angle.sin()[:, None, None], angle.cos()[:, None, None]
    return torch.eye(3) + s * k + (1 - c) * (k @ k)


def joint_motion(kind: Tensor, axis: Tensor, pivot: Tensor, amount: Tensor) -> Tensor:
    """(B, 4, 4) rigid motion of a joint: rotation by `amount` about the line (pivot, axis) where
    kind == REVOLUTE, translation by `amount` along `axis` where PRISMATIC. All inputs batched (B, ...)."""
    is_rev = kind == REVOLUTE
    rot = torch.where(is_rev[:, None, None], axis_angle_matrix(axis, amount), torch.eye(3).expand(kind.shape[0], 3, 3))
    shift = torch.where(is_rev[:, None], pivot - (rot @ pivot[..., None])[..., 0], axis * amount[:, None])
    motion = torch.eye(4).repeat(kind.shape[0], 1, 1)
    motion[:, :3, :3], motion[:, :3, 3] = rot, shift
    return motion


def _unit(batch: int, g: torch.Generator) -> Tensor:
    v = torch.randn(batch, 3, generator=g)
    return v / v.norm(dim=-1, keepdim=True)


def _uniform(batch: int, lo_hi: tuple[float, float], g: torch.Generator) -> Tensor:
    lo, hi = lo_hi
    return lo + (hi - lo) * torch.rand(batch, generator=g)


def sample_instances(batch: int, g: torch.Generator) -> tuple[Tensor, Tensor, Tensor, list[str]]:
    """Random geometric instances: (template_id (B,), params (B, K) padded, mask (B, K), names)."""
    names = aot.geometric_names()
    k = max_params()
    tid = torch.randint(0, len(names), (batch,), generator=g)
    params, mask = torch.zeros(batch, k), torch.zeros(batch, k, dtype=torch.bool)
    for i, name in enumerate(names):
        rows = (tid == i).nonzero().flatten()
        if rows.numel() == 0:
            continue
        t = aot.template(name)
        p = t.sample_params(rows.numel(), seed=int(torch.randint(0, 2**31 - 1, (1,), generator=g)))
        params[rows, : t.num_params] = p.float()
        mask[rows, : t.num_params] = True
    return tid, params, mask, names


def _per_template(names: list[str], tid: Tensor, fn, g: torch.Generator, out: Tensor) -> Tensor:
    """Fill out[rows] = fn(name, rows, seed) for the rows of each template present in tid (B,)."""
    for i, name in enumerate(names):
        rows = (tid == i).nonzero().flatten()
        if rows.numel():
            out[rows] = fn(name, rows, int(torch.randint(0, 2**31 - 1, (1,), generator=g)))
    return out


def _own(params: Tensor, name: str) -> Tensor:
    """The template's own columns of zero-padded params (B, K)."""
    return params[:, : aot.template(name).num_params]


def _render(names: list[str], tid: Tensor, params: Tensor, pose: Tensor, camera: Tensor, n: int,
            g: torch.Generator) -> Tensor:
    """Partial views of mixed templates from cameras (B, 3): (B, n, 3) world."""
    render = lambda name, r, seed: aot.render_partial(name, _own(params[r], name), pose[r], camera[r], n, seed)  # noqa: E731
    return _per_template(names, tid, render, g, torch.zeros(tid.shape[0], n, 3))


def _cameras(names: list[str], tid: Tensor, params: Tensor, pose: Tensor, g: torch.Generator) -> Tensor:
    """(B, 3) random cameras in front of each instance."""
    cams = lambda name, r, seed: aot.cameras(name, _own(params[r], name), pose[r], seed)  # noqa: E731
    return _per_template(names, tid, cams, g, torch.zeros(tid.shape[0], 3))


def _sizes(names: list[str], tid: Tensor, params: Tensor) -> Tensor:
    """(B,) largest bounding-box side of each instance."""
    out = torch.zeros(tid.shape[0])
    for i, name in enumerate(names):
        rows = tid == i
        if rows.any():
            out[rows] = aot.size(name, _own(params[rows], name)).detach()
    return out


def _radius(cloud: Tensor) -> Tensor:
    """(B, P, 3) -> (B,) largest distance of a point to the cloud's centroid."""
    return (cloud - cloud.mean(1, keepdim=True)).norm(dim=-1).max(1).values.clamp(min=1e-4)


def static_patch(part: Tensor, n: int, g: torch.Generator) -> Tensor:
    """Points of a flat static surface touching the part: part (B, P, 3) -> (B, n, 3).

    The plane is tangent to the part at its extreme point along a random normal, and the patch is
    about the part's size, like the door around a handle or the frame around a drawer front.
    """
    b = part.shape[0]
    normal = _unit(b, g)
    centre = part.mean(1)
    radius = _radius(part)
    support = (part - centre[:, None]) @ normal[..., None]  # (B, P, 1)
    origin = centre + normal * support.max(1).values
    helper = torch.where(normal[:, 2:3].abs() < 0.9, torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0]))
    u = torch.linalg.cross(normal, helper)
    u = u / u.norm(dim=-1, keepdim=True)
    v = torch.linalg.cross(normal, u)
    ab = (torch.rand(b, n, 2, generator=g) * 2 - 1) * 1.5 * radius[:, None, None]
    return origin[:, None] + ab[..., :1] * u[:, None] + ab[..., 1:] * v[:, None]


def augment(cloud: Tensor, cfg: DataConfig, g: torch.Generator, static: Tensor | None = None) -> Tensor:
    """Leftover static points (optionally), then aot_core's noise, dropout and outliers at a random
    rate per cloud, then a shuffle: (B, P, 3) -> (B, P, 3).

    static: (B, M, 3) candidate static-surface points (M >= P * static_surface_max), or None.
    """
    b, p, _ = cloud.shape
    out = cloud.clone()
    for i in range(b):
        if static is not None and float(torch.rand(1, generator=g)) < cfg.static_surface_prob:
            m = int(p * float(torch.rand(1, generator=g)) * cfg.static_surface_max)
            out[i, :m] = static[i, torch.randperm(static.shape[1], generator=g)[:m]]
        dropout, outliers = (float(torch.rand(1, generator=g)) * x for x in (cfg.dropout_max, cfg.outlier_max))
        out[i] = aot.augment(out[i : i + 1], cfg.noise_std, dropout, outliers,
                             int(torch.randint(0, 2**31 - 1, (1,), generator=g)))[0]
    # Shuffle so that no network can learn from where in the array a point sits.
    perm = torch.argsort(torch.rand(b, p, generator=g), dim=1)
    return torch.gather(out, 1, perm[..., None].expand(-1, -1, 3))


def _poses(batch: int, g: torch.Generator) -> Tensor:
    pose = torch.eye(4).repeat(batch, 1, 1)
    pose[:, :3, :3] = random_rotation(batch, g)
    pose[:, :3, 3] = (torch.rand(batch, 3, generator=g) * 2 - 1) * 0.5
    return pose


def geometric_batch(batch: int, seed: int, cfg: DataConfig = DataConfig()) -> GeometricBatch:
    """One seeded batch of augmented single-view renders of random geometric AOTs."""
    g = torch.Generator().manual_seed(seed)
    tid, params, mask, names = sample_instances(batch, g)
    pose = _poses(batch, g)
    cloud = _render(names, tid, params, pose, _cameras(names, tid, params, pose, g), cfg.points, g)
    cloud = augment(cloud, cfg, g, static=static_patch(cloud, cfg.points, g))
    return GeometricBatch(cloud, tid, params, mask, pose)


def kinematic_batch(batch: int, seed: int, cfg: DataConfig = DataConfig()) -> KinematicBatch:
    """One seeded batch of (initial, final) renders of instances moved by a revolute or prismatic joint."""
    g = torch.Generator().manual_seed(seed)
    tid, params, _, names = sample_instances(batch, g)
    pose = _poses(batch, g)
    centre = pose[:, :3, 3]
    radius = _sizes(names, tid, params)
    kind = torch.randint(0, 2, (batch,), generator=g)
    axis = _unit(batch, g)
    is_rev = kind == REVOLUTE
    amount = torch.where(is_rev, _uniform(batch, cfg.revolute_amount, g),
                         _uniform(batch, cfg.prismatic_amount, g) * radius)
    # Revolute: rotate about a line through `through`; prismatic: translate along `axis`.
    offset = torch.linalg.cross(axis, _unit(batch, g))
    offset = offset / offset.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    through = centre + offset * (radius * cfg.pivot_offset_max * torch.rand(batch, generator=g))[:, None]
    motion = joint_motion(kind, axis, through, amount)
    camera = _cameras(names, tid, params, pose, g)
    initial = _render(names, tid, params, pose, camera, cfg.points, g)
    final = _render(names, tid, params, motion @ pose, camera, cfg.points, g)
    # One static surface (touching the initial part), fixed in the world; each cloud keeps some of it
    # with probability `static_surface_prob`, independently of the other.
    static = static_patch(initial, cfg.points, g)
    part = initial
    initial, final = augment(initial, cfg, g, static), augment(final, cfg, g, static)
    c0 = initial.mean(1)
    pivot = through + axis * ((c0 - through) * axis).sum(-1, keepdim=True)
    pivot = torch.where(is_rev[:, None], pivot, torch.zeros_like(pivot))
    return KinematicBatch(initial, final, kind, axis, pivot, amount, tid, params, pose, part, static)


def stream(kind: str, batch: int, seed: int, start: int = 0, rank: int = 0, world: int = 1,
           cfg: DataConfig = DataConfig()) -> Iterator[GeometricBatch | KinematicBatch]:
    """Endless batches `start, start + 1, ...`; batch i of rank r is seeded by (seed, i, r) only."""
    make = {"geometric": geometric_batch, "kinematic": kinematic_batch}[kind]
    i = start
    while True:
        yield make(batch, batch_seed(seed, i, rank, world), cfg)
        i += 1


def batch_seed(seed: int, index: int, rank: int = 0, world: int = 1) -> int:
    """The seed of batch `index` on DDP rank `rank` of `world` (distinct for every triple)."""
    return (seed * 1_000_003 + index * world + rank) % (2**63 - 1)


def held_out_seed(seed: int) -> int:
    """A seed whose batches never coincide with any training batch of `seed` (for evaluation)."""
    return seed + 7_777_777


__all__ = [
    "DataConfig", "GeometricBatch", "KinematicBatch", "geometric_batch", "kinematic_batch", "stream",
    "batch_seed", "held_out_seed", "max_params", "KINEMATIC_NAMES", "REVOLUTE", "PRISMATIC",
    "random_rotation", "axis_angle_matrix", "joint_motion",
]
