"""Exact point-to-triangle distance (hand-worked values, a brute-force reference) and Point2Mesh."""

from __future__ import annotations

import math

import torch

import aot_core
from aot_core.losses import point_triangle_distance

TRI = torch.tensor([[[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]])


def test_point_triangle_distance_by_hand():
    pts = torch.tensor([[[0.2, 0.2, 0.5], [2.0, 0.0, 0.0], [-1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.5, -0.3, -0.4],
                         [0.1, 0.1, 0.0]]])
    want = torch.tensor([[0.5, 1.0, math.sqrt(2.0), math.sqrt(0.5), 0.5, 0.0]])
    assert torch.allclose(point_triangle_distance(pts, TRI), want, atol=1e-6)
    # A degenerate (segment) triangle: distance to the segment.
    seg = torch.tensor([[[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]])
    assert torch.allclose(point_triangle_distance(torch.tensor([[[0.5, 1.0, 0.0]]]), seg), torch.tensor([[1.0]]))


def test_point_triangle_distance_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    tris = torch.randn(2, 6, 3, 3, generator=g, dtype=torch.float64)
    pts = torch.randn(2, 40, 3, generator=g, dtype=torch.float64) * 1.5
    exact = point_triangle_distance(pts, tris, chunk=50)  # small chunks exercise the split
    k = 200
    u, v = torch.meshgrid(torch.linspace(0, 1, k, dtype=torch.float64), torch.linspace(0, 1, k, dtype=torch.float64), indexing="ij")
    keep = (u + v) <= 1
    w = torch.stack([1 - u[keep] - v[keep], u[keep], v[keep]], -1)  # (S, 3) barycentric grid
    dense = torch.einsum("sk,bfkd->bfsd", w, tris).flatten(1, 2)  # (B, F*S, 3)
    ref = torch.cdist(pts, dense).amin(-1)
    spacing = tris.flatten(1, 2).norm(dim=-1).max() * 2 / k
    assert (exact <= ref + 1e-9).all() and (ref - exact <= spacing).all()


def test_point2mesh_is_zero_on_the_surface_and_fits_parameters():
    cyl = aot_core.get("cylinder")
    truth = torch.tensor([[0.3, 0.5]])
    pts = cyl.sample_surface(truth, 512, seed=0)
    assert aot_core.point2mesh_loss(cyl, truth, pts) < 1e-6
    guess = torch.tensor([[0.25, 0.5]], requires_grad=True)
    loss = aot_core.point2mesh_loss(cyl, guess, pts)
    loss.backward()
    assert loss > 0.01 and guess.grad[0, 0] < 0  # the radius must grow
    # Through a pose: the same points moved with the pose give the same loss.
    m = torch.eye(4)[None].clone()
    m[0, :3, 3] = torch.tensor([0.5, -1.0, 2.0])
    moved = pts + m[:, None, :3, 3]
    assert torch.allclose(aot_core.point2mesh_loss(cyl, truth, moved, pose=m), aot_core.point2mesh_loss(cyl, truth, pts), atol=1e-7)
    assert aot_core.point2mesh_loss(cyl, truth, pts, reduction="batch").shape == (1,)
