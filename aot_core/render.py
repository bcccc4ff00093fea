"""Renderer: uniform surface samples, single-view partial clouds, augmentations.

`render_partial` is batched and loop-free over points: it culls the mesh's back facets (normal away
from the camera), samples `oversample * n_points` points on the others (area-weighted, lifted onto
the exact surface), keeps the points within a depth tolerance of the nearest point of their pixel on
a coarse perspective z-buffer (`scatter_reduce` amin), and takes exactly `n_points` visible points
(repeating some only when fewer are visible).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch

from .meshing import SurfaceMesh
from .safe import safe_norm
from .transforms import apply, rotate

if TYPE_CHECKING:  # pragma: no cover
    from .template import GeometricTemplate

Tensor = torch.Tensor


def _generator(seed: int | None) -> torch.Generator | None:
    return None if seed is None else torch.Generator().manual_seed(int(seed))


def _rand(shape, g: torch.Generator | None, dtype) -> Tensor:
    return torch.rand(*shape, generator=g, dtype=dtype)


def facet_normals(surf: SurfaceMesh) -> tuple[Tensor, Tensor, Tensor]:
    """Template-frame vertices (B, V, 3), facet cross products (B, F, 3) (length = 2 x area), areas (B, F)."""
    v = surf.vertices()
    tri = v[:, surf.faces]  # (B, F, 3, 3)
    cross = torch.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    return v, cross, safe_norm(cross.detach()) / 2


def _sample_faces(surf: SurfaceMesh, weight: Tensor, n_points: int, g: torch.Generator | None) -> tuple[Tensor, Tensor]:
    """Points on facets drawn with probability ∝ weight (B, F). -> points (B, n, 3), facet ids (B, n).

    Barycentric weights are uniform in the facet; surface coordinates are interpolated and lifted,
    so points lie on the exact surface and are differentiable in the parameters.
    """
    b, dtype = weight.shape[0], surf.coords.dtype
    cdf = weight.cumsum(-1)
    u = _rand((b, n_points), g, dtype) * cdf[:, -1:]
    face = torch.searchsorted(cdf, u).clamp_max(weight.shape[1] - 1)  # (B, n)
    r = _rand((b, n_points, 2), g, dtype)
    s = torch.sqrt(r[..., :1])
    w1, w2 = s * (1 - r[..., 1:]), s * r[..., 1:]
    # Per-facet corner coordinates, then one gather per point: (B, F, 9) -> (B, n, 9).
    corners = surf.coords[:, surf.faces].flatten(-2)
    cv = torch.gather(corners, 1, face[..., None].expand(-1, -1, 9))
    c0, c1, c2 = cv[..., :3], cv[..., 3:6], cv[..., 6:]
    coords = c0 + w1 * (c1 - c0) + w2 * (c2 - c0)
    first = surf.faces[:, 0]
    return surf.lift(coords, surf.cylindrical[first][face], surf.part[first][face]), face


def sample_surface(surf: SurfaceMesh, n_points: int, seed: int | None = 0) -> tuple[Tensor, Tensor]:
    """Area-weighted uniform samples on a SurfaceMesh, lifted onto the exact surface.

    -> points (B, n, 3) differentiable in the parameters, unit facet normals (B, n, 3).
    `seed=None` uses torch's global generator.
    """
    _, cross, area = facet_normals(surf)
    if not (area.sum(-1) > 0).all():
        raise ValueError("sample_surface: a shape has zero surface area; check its parameters")
    pts, face = _sample_faces(surf, area, n_points, _generator(seed))
    nrm = torch.gather(cross, 1, face[..., None].expand(-1, -1, 3))
    return pts, nrm / safe_norm(nrm, keepdim=True).clamp_min(1e-30)


def default_camera(template: "GeometricTemplate", params: Tensor, pose: Tensor | None = None) -> Tensor:
    """A camera in front of (+x), right of (-y) and above (+z) the template, 2.5 sizes + 0.3 m away.

    params: (B, n), pose: (B, 4, 4) or None -> camera positions (B, 3) in the world.
    """
    v, _ = template.mesh(params)
    centre = ((v.amax(1) + v.amin(1)) / 2).detach()
    size = (v.amax(1) - v.amin(1)).amax(-1).detach()
    d = torch.tensor([1.0, -0.6, 0.7], dtype=v.dtype)
    d = (d / d.norm()).expand_as(centre)
    cam = centre + (2.5 * size + 0.3)[:, None] * d
    return cam if pose is None else apply(pose, cam[:, None])[:, 0]


def random_cameras(template: "GeometricTemplate", params: Tensor, pose: Tensor | None = None, seed: int | None = 0,
                   azimuth: tuple[float, float] = (-math.pi / 3, math.pi / 3),
                   elevation: tuple[float, float] = (-math.pi / 12, math.pi / 3),
                   distance: tuple[float, float] = (2.0, 4.0)) -> Tensor:
    """Random views around the template's front (+x): azimuth about z from +x, elevation above the
    xy plane, distance in template sizes (+ 0.2 m) from the bounding-box centre. -> (B, 3) world."""
    g = _generator(seed)
    v, _ = template.mesh(params)
    b, dtype = v.shape[0], v.dtype
    centre = ((v.amax(1) + v.amin(1)) / 2).detach()
    size = (v.amax(1) - v.amin(1)).amax(-1).detach()
    az = azimuth[0] + (azimuth[1] - azimuth[0]) * _rand((b,), g, dtype)
    el = elevation[0] + (elevation[1] - elevation[0]) * _rand((b,), g, dtype)
    dist = (distance[0] + (distance[1] - distance[0]) * _rand((b,), g, dtype)) * size + 0.2
    d = torch.stack([torch.cos(el) * torch.cos(az), torch.cos(el) * torch.sin(az), torch.sin(el)], -1)
    cam = centre + dist[:, None] * d
    return cam if pose is None else apply(pose, cam[:, None])[:, 0]


def _camera_rotation(cam: Tensor, target: Tensor) -> Tensor:
    """Rows right, up, forward (B, 3, 3) of z-up cameras at cam (B, 3) looking at target (B, 3)."""
    f = target - cam
    f = f / safe_norm(f, keepdim=True).clamp_min(1e-12)
    up = torch.zeros_like(f)
    up[:, 2] = 1.0
    alt = torch.zeros_like(f)
    alt[:, 0] = 1.0
    up = torch.where((f[:, 2:].abs() > 0.999), alt, up)
    r = torch.cross(f, up, dim=-1)
    r = r / safe_norm(r, keepdim=True)
    return torch.stack([r, torch.cross(r, f, dim=-1), f], 1)


def zbuffer_visible(points: Tensor, slope: Tensor, camera_pos: Tensor, centre: Tensor, radius: Tensor,
                    grid: int, depth_tol: float = 1.0) -> Tensor:
    """Which points a pinhole camera sees, by a coarse z-buffer. -> (B, M) bool.

    points: (B, M, 3) world; slope: (B, M) tan of the angle between each point's surface normal and
    its view ray; camera_pos, centre: (B, 3); radius: (B,) of a sphere bounding the object, which
    the `grid` x `grid` image frames. The z-buffer holds each pixel's nearest
    depth, min-filtered over 3x3 pixels to close holes. A point is visible if its depth exceeds that
    by at most `depth_tol * (1 + 2.5 tan(a))` pixel footprints, `a` the angle between the view ray
    and the normal of that nearest point: a slanted surface's own depth varies that much across the
    filter, while a surface hidden behind a facing one gets a tight tolerance.
    """
    b, m, _ = points.shape
    rot = _camera_rotation(camera_pos, centre)
    rel = points.detach() - camera_pos[:, None]
    cam = rel @ rot.transpose(1, 2)  # (B, M, 3): right, up, depth
    depth = cam[..., 2]
    dist = safe_norm(centre - camera_pos)
    half = (radius / (dist ** 2 - radius ** 2).clamp_min(1e-12).sqrt()).clamp_max(10.0)  # tan of the half view angle
    half = torch.where(dist > radius, half, 10.0)[:, None]
    ahead = depth > 1e-6
    scale = (grid / (2 * half))[..., None]
    cell = ((cam[..., :2] / depth.clamp_min(1e-6)[..., None] + half[..., None]) * scale).long().clamp_(0, grid - 1)
    pix = (cell[..., 1] * grid + cell[..., 0] + (torch.arange(b) * (grid * grid))[:, None]).reshape(-1)
    d = torch.where(ahead, depth, float("inf")).reshape(-1)
    n_pix = b * grid * grid
    zbuf = torch.full((n_pix,), float("inf"), dtype=depth.dtype).scatter_reduce_(0, pix, d, "amin")
    # The slope of each pixel's nearest point: the occluder's local plane sets the tolerance.
    zslope = torch.zeros(n_pix, dtype=depth.dtype).scatter_reduce_(
        0, pix, torch.where(d <= zbuf[pix], slope.reshape(-1), 0.0), "amax")
    # A 3x3 min filter closes one-pixel holes that sparse near surfaces would leave for far ones.
    neg, idx = torch.nn.functional.max_pool2d(-zbuf.view(b, 1, grid, grid), 3, stride=1, padding=1, return_indices=True)
    near = torch.stack([-neg.reshape(b, -1), zslope.view(b, -1).gather(1, idx.view(b, -1))], -1).view(-1, 2)[pix]
    # Tolerance: depth_tol * (1 + 2.5 tan(a)) pixel footprints (world size of a pixel at the depth).
    tol = (depth_tol * (2 * half / grid)) * depth * (1 + 2.5 * near[:, 1].view(b, m))
    return ahead & (depth <= near[:, 0].view(b, m) + tol)


def resample(points: Tensor, keep: Tensor, n_points: int) -> tuple[Tensor, Tensor]:
    """Exactly n_points of the kept points per row: the first n_points kept ones, cycled if fewer.

    The rows' points must be i.i.d. samples, so taking them in index order is a uniform random
    subset. points: (B, M, 3), keep: (B, M) bool -> (B, n_points, 3), kept counts (B,).
    Raises ValueError for a row with nothing kept.
    """
    b, m, _ = points.shape
    count = keep.sum(1)
    if (count == 0).any():
        raise ValueError("no point is visible from the camera for some instances: move camera_pos outside "
                         "the object, in front of its surface")
    rank = keep.cumsum(1) - 1  # rank of each kept point among its row's kept points
    slot = torch.where(keep, rank, n_points).clamp_(max=n_points)
    kept_idx = torch.zeros(b, n_points + 1, dtype=torch.long).scatter_(1, slot, torch.arange(m).expand(b, m))
    pick = torch.arange(n_points)[None] % count.clamp_max(n_points)[:, None]
    sel = kept_idx.gather(1, pick)
    return points.gather(1, sel[..., None].expand(-1, -1, 3)), count


def _rows(surf: SurfaceMesh, rows: Tensor) -> SurfaceMesh:
    """The same mesh for a subset of batch rows (B',)."""
    return SurfaceMesh(surf.coords[rows], surf.cylindrical, surf.faces, surf.part, surf.poses[rows], surf.posed)


def _render_candidates(surf: SurfaceMesh, weight: Tensor, slope: Tensor, pose: Tensor | None, camera_pos: Tensor,
                       centre: Tensor, radius: Tensor, n_points: int, m: int, grid: int | None, depth_tol: float,
                       g: torch.Generator | None) -> tuple[Tensor, Tensor]:
    """One pass: m candidates on the facing facets, z-buffered, resampled to n_points. -> (B, n, 3), (B,).

    weight, slope: (B, F) facet sampling weights and view slopes (tan of normal-to-view angle).
    """
    pts, face = _sample_faces(surf, weight, m, g)
    if pose is not None:
        pts = apply(pose, pts)
    keep = zbuffer_visible(pts, torch.gather(slope, 1, face), camera_pos, centre, radius,
                           grid or max(8, int(round(math.sqrt(m / 4)))), depth_tol)
    return resample(pts, keep, n_points)


def render_partial(template: "GeometricTemplate", params: Tensor, n_points: int, camera_pos: Tensor | None = None,
                   pose: Tensor | None = None, seed: int | None = 0, oversample: float = 1.4,
                   retry_oversample: float = 3.0, grid: int | None = None, depth_tol: float = 1.0,
                   return_count: bool = False):
    """Single-view partial point cloud of a geometric template from a virtual pinhole camera.

    params: (B, n); camera_pos: (B, 3) or (3,) world positions, each looking at its object's centre
    (`default_camera` if None); pose: (B, 4, 4) or None. `oversample * n_points` candidates are
    drawn on the facets that face the camera; instances that show fewer than n_points of them
    (self-occlusion) are rendered again with `retry_oversample * n_points`. `grid` (default
    sqrt(candidates / 4)) is the z-buffer resolution across the object's bounding sphere.
    -> (B, n_points, 3) world points, differentiable in params; with `return_count`, also the number
    of visible candidates (B,) (fewer than n_points means points were repeated to fill the cloud).
    """
    if n_points < 1:
        raise ValueError(f"render_partial: n_points must be >= 1, got {n_points}")
    b = params.shape[0]
    surf = template.surface(params)
    v, cross, area = facet_normals(surf)
    if pose is not None:
        if pose.shape != (b, 4, 4):
            raise ValueError(f"render_partial: pose must be (B={b}, 4, 4), got {tuple(pose.shape)}")
        v, cross = apply(pose, v), rotate(pose, cross)
    if camera_pos is None:
        camera_pos = default_camera(template, params, pose)
    camera_pos = torch.as_tensor(camera_pos, dtype=params.dtype)
    if camera_pos.shape == (3,):
        camera_pos = camera_pos.expand(b, 3)
    if camera_pos.shape != (b, 3) or not torch.isfinite(camera_pos).all():
        raise ValueError(f"render_partial: camera_pos must be finite with shape (B={b}, 3) or (3,), "
                         f"got {tuple(camera_pos.shape)}")
    vd, cross = v.detach(), cross.detach()
    view = camera_pos[:, None] - vd[:, surf.faces].mean(2)  # (B, F, 3) facet centre -> camera
    cos = (cross * view).sum(-1) / (2 * area * torch.linalg.vector_norm(view, dim=-1)).clamp_min(1e-30)
    weight = area * (cos > 0)
    # Per-facet view slope tan(a), capped at a ~76° incidence (the facet's centre stands for its points).
    slope = torch.sqrt(1 - cos.clamp(0.25, 1.0) ** 2) / cos.clamp(0.25, 1.0)
    if not (weight.sum(-1) > 0).all():
        raise ValueError("render_partial: no surface faces the camera for some instances; move camera_pos "
                         "outside the object")
    lo, hi = vd.amin(1), vd.amax(1)
    centre, radius = (lo + hi) / 2, safe_norm(hi - lo) / 2
    g = _generator(seed)
    args = (camera_pos, centre, radius)
    cloud, count = _render_candidates(surf, weight, slope, pose, *args, n_points,
                                      max(n_points, int(oversample * n_points)), grid, depth_tol, g)
    short = (count < n_points).nonzero()[:, 0]
    if retry_oversample > oversample and len(short) > 0:
        sub = _render_candidates(_rows(surf, short), weight[short], slope[short], None if pose is None else pose[short],
                                 *(a[short] for a in args), n_points, int(retry_oversample * n_points), grid, depth_tol, g)
        cloud, count = cloud.index_copy(0, short, sub[0]), count.index_copy(0, short, sub[1])
    return (cloud, count) if return_count else cloud


def augment(points: Tensor, noise_std: float = 0.0, dropout: float = 0.0, outlier_ratio: float = 0.0,
            seed: int | None = 0) -> Tensor:
    """Sensor-like corruption of clouds, keeping their size. points: (B, N, 3) -> (B, N, 3).

    - `noise_std`: Gaussian noise (metres) on every coordinate;
    - `dropout`: fraction of points dropped, each replaced by a copy of a random kept point;
    - `outlier_ratio`: fraction of points replaced by uniform points in the cloud's bounding box
      enlarged by 10% on each side.
    """
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"augment: points must have shape (B, N, 3), got {tuple(points.shape)}")
    if not torch.isfinite(points).all():
        raise ValueError("augment: points contain NaN/inf; check the cloud before augmenting")
    for name, v in (("dropout", dropout), ("outlier_ratio", outlier_ratio)):
        if not 0.0 <= v < 1.0:
            raise ValueError(f"augment: {name} must be in [0, 1), got {v}")
    if noise_std < 0:
        raise ValueError(f"augment: noise_std must be >= 0, got {noise_std}")
    g = _generator(seed)
    b, n, _ = points.shape
    out = points
    if dropout > 0:
        keep = _rand((b, n), g, points.dtype) >= dropout
        keep[:, 0] |= ~keep.any(1)  # never drop everything
        # Copies of random kept points: shuffle, then take kept points in (shuffled) order.
        perm = _rand((b, n), g, points.dtype).argsort(1)
        kept, _ = resample(out.gather(1, perm[..., None].expand(-1, -1, 3)), keep.gather(1, perm), n)
        out = torch.where(keep[..., None], out, kept)
    if noise_std > 0:
        out = out + noise_std * torch.randn(b, n, 3, generator=g, dtype=points.dtype)
    if outlier_ratio > 0:
        lo, hi = out.amin(1, keepdim=True), out.amax(1, keepdim=True)
        pad = 0.1 * (hi - lo)
        uni = lo - pad + (hi - lo + 2 * pad) * _rand((b, n, 3), g, points.dtype)
        out = torch.where((_rand((b, n), g, points.dtype) < outlier_ratio)[..., None], uni, out)
    return out
