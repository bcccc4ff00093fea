"""Losses and exact distances: Point2Mesh through the SDF, and an exact point-to-triangle distance.

No pytorch3d: `point_triangle_distance` is plain torch (plane distance where the projection falls
inside the triangle, else the nearest edge), chunked to bound memory.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from .safe import safe_div, safe_norm, segment_distance

if TYPE_CHECKING:  # pragma: no cover
    from .template import GeometricTemplate

Tensor = torch.Tensor


def _dot(a: Tensor, b: Tensor) -> Tensor:
    return (a * b).sum(-1)


def _point_triangle(p: Tensor, a: Tensor, b: Tensor, c: Tensor) -> Tensor:
    """Broadcast distance from p to triangles (a, b, c); all (..., 3) -> (...)."""
    n = torch.cross(b - a, c - a, dim=-1)
    nn = _dot(n, n)
    inside = ((_dot(torch.cross(b - a, p - a, dim=-1), n) >= 0) & (_dot(torch.cross(c - b, p - b, dim=-1), n) >= 0)
              & (_dot(torch.cross(a - c, p - c, dim=-1), n) >= 0) & (nn > 1e-30))
    plane = safe_div(_dot(p - a, n).abs(), safe_norm(n))
    edges = torch.minimum(torch.minimum(segment_distance(p, a, b), segment_distance(p, b, c)), segment_distance(p, c, a))
    return torch.where(inside, plane, edges)


def point_triangle_distance(points: Tensor, triangles: Tensor, chunk: int = 1 << 20) -> Tensor:
    """Exact distance from each point to the nearest triangle.

    points: (B, P, 3); triangles: (B, F, 3, 3) -> (B, P). Work is split so that at most about
    `chunk` (point, triangle) pairs per batch row are alive at once.
    """
    if points.dim() != 3 or triangles.dim() != 4 or triangles.shape[-2:] != (3, 3):
        raise ValueError(f"point_triangle_distance: need points (B, P, 3) and triangles (B, F, 3, 3), "
                         f"got {tuple(points.shape)} and {tuple(triangles.shape)}")
    step = max(1, chunk // max(1, triangles.shape[1]))
    a, b, c = (triangles[:, None, :, k] for k in range(3))
    out = [_point_triangle(points[:, i:i + step, None], a, b, c).amin(-1) for i in range(0, points.shape[1], step)]
    return torch.cat(out, 1)


def point_mesh_distance(points: Tensor, vertices: Tensor, faces: Tensor) -> Tensor:
    """Exact point-to-mesh distance. points: (B, P, 3), vertices: (B, V, 3), faces: (F, 3) -> (B, P)."""
    return point_triangle_distance(points, vertices[:, faces])


def point2mesh_loss(template: "GeometricTemplate", params: Tensor, points: Tensor, pose: Tensor | None = None,
                    reduction: str = "mean") -> Tensor:
    """Point-to-surface loss: |sdf| of observed points under the template, differentiable in params and pose.

    params: (B, n); points: (B, P, 3) world (template frame if pose is None); pose: (B, 4, 4).
    reduction: "mean" -> scalar, "batch" -> (B,) per-instance means, "none" -> (B, P).
    """
    if not torch.isfinite(points).all():
        raise ValueError("point2mesh_loss: points contain NaN/inf; check the observed cloud")
    d = template.sdf(points, params, pose).abs()
    if reduction == "none":
        return d
    if reduction == "batch":
        return d.mean(1)
    if reduction == "mean":
        return d.mean()
    raise ValueError(f"point2mesh_loss: reduction must be 'mean', 'batch' or 'none', got {reduction!r}")
