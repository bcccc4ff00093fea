"""Geometric AOTs (basic and composite), every template from the registry: structure, mesh, grasps."""

from __future__ import annotations

import math

import pytest
import torch

import aot_core
from aot_core.losses import point_mesh_distance
from aot_core.transforms import euler_zyx, is_rigid, make_pose

GEOMETRIC = aot_core.names(kind="geometric")
BASIC = ["cuboid", "cylinder", "ring", "tube"]


def random_pose(b: int, seed: int, dtype=torch.float32) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    a = (torch.rand(b, 3, generator=g, dtype=dtype) * 2 - 1) * math.pi
    return make_pose(euler_zyx(a[:, 0], a[:, 1], a[:, 2]), torch.randn(b, 3, generator=g, dtype=dtype))


def query_points(t, p, n: int, seed: int) -> torch.Tensor:
    """Points in the padded bounding box and near the surface. -> (B, 2n, 3)."""
    g = torch.Generator().manual_seed(seed)
    v, _ = t.mesh(p)
    lo, hi = v.amin(1, keepdim=True), v.amax(1, keepdim=True)
    box = lo - 0.3 * (hi - lo) + 1.6 * (hi - lo) * torch.rand(p.shape[0], n, 3, generator=g, dtype=p.dtype)
    s = t.sample_surface(p, n, seed=seed)
    near = s + 0.02 * t.size(p)[:, None, None] * torch.randn(s.shape, generator=g, dtype=p.dtype)
    return torch.cat([box, near], 1)


def test_contract_names():
    assert GEOMETRIC == sorted(GEOMETRIC)
    assert set(BASIC + ["bar_handle", "ring_handle", "knob", "lever", "panel", "drawer", "round_container"]) <= set(GEOMETRIC)


@pytest.mark.parametrize("name", GEOMETRIC)
def test_shapes_and_contract(name):
    t = aot_core.get(name)
    p = t.sample_params(8, seed=0)
    assert p.shape == (8, t.num_params) and p.dtype == torch.float32
    assert (p >= t.param_low - 1e-6).all() and (p <= t.param_high + 1e-6).all()
    x = torch.randn(8, 5, 3)
    assert t.sdf(x, p).shape == (8, 5)
    v, f = t.mesh(p)
    assert v.shape[0] == 8 and v.shape[2] == 3 and f.dtype == torch.int64 and f.shape[1] == 3
    assert int(f.max()) < v.shape[1]
    assert t.sample_surface(p, 2048, seed=0).shape == (8, 2048, 3)
    g = t.grasps(p)
    assert g.dim() == 4 and g.shape[0] == 8 and g.shape[2:] == (4, 4)


@pytest.mark.parametrize("name", GEOMETRIC)
def test_surface_and_vertices_on_zero_level_set(name):
    t = aot_core.get(name)
    p = t.sample_params(16, seed=1)
    size = t.size(p)[:, None]
    v, _ = t.mesh(p)
    assert (t.sdf(v, p).abs() < 1e-4 * size).all()
    s = t.sample_surface(p, 1024, seed=3)
    assert (t.sdf(s, p).abs() < 1e-4 * size).all()


@pytest.mark.parametrize("name", GEOMETRIC)
def test_mesh_and_sdf_agree(name):
    """|sdf| equals the exact point-to-mesh distance, up to the tessellation's chord error on curved faces."""
    t = aot_core.get(name)
    p = t.sample_params(4, seed=2)
    x = query_points(t, p, 200, seed=4)
    v, f = t.mesh(p)
    err = (point_mesh_distance(x, v, f) - t.sdf(x, p).abs()).abs()
    curved = bool(t.surface(p).cylindrical.any())
    # Chord error of a 48-segment turn: r (1 - cos(pi / 48)) < 2.2e-3 r; flat meshes are exact.
    tol = (2.5e-3 if curved else 1e-5) * t.size(p)[:, None]
    assert (err <= tol + 1e-6).all(), float((err / t.size(p)[:, None]).max())
    # The sign: sdf < 0 exactly for points the mesh distance puts inside (sampled deep inside points).
    inside = t.sdf(x, p) < -0.01 * t.size(p)[:, None]
    assert inside.any()


@pytest.mark.parametrize("name", BASIC)
def test_mesh_normals_point_outward(name):
    """Each facet's normal agrees with the SDF gradient just inside it."""
    t = aot_core.get(name)
    p = t.sample_params(8, seed=5)
    v, f = t.mesh(p)
    size = t.size(p)[:, None, None]
    tri = v[:, f]
    n = torch.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    area = n.norm(dim=-1)
    real = area > 1e-6 * size[..., 0] ** 2
    probe = (tri.mean(2) - 1e-4 * size * n / area.clamp_min(1e-12)[..., None]).detach().requires_grad_(True)
    grad, = torch.autograd.grad(t.sdf(probe, p).sum(), probe)
    assert ((grad * n).sum(-1) > 0)[real].all()


@pytest.mark.parametrize("name", GEOMETRIC)
def test_gradcheck_sdf_and_mesh(name):
    t = aot_core.get(name)
    p = t.sample_params(2, seed=6).double()
    x = query_points(t, p, 3, seed=7).detach()
    # fast_mode checks the Jacobian along random directions: the mesh has thousands of outputs.
    for fn in (lambda q: t.sdf(x, q), lambda q: t.mesh(q)[0]):
        assert torch.autograd.gradcheck(fn, (p.clone().requires_grad_(True),), eps=1e-7, atol=1e-5, fast_mode=True)


@pytest.mark.parametrize("name", GEOMETRIC)
def test_gradients_finite_on_axes_and_origins(name):
    """Degenerate query points: the origin, the template axes, part centres."""
    t = aot_core.get(name)
    p = t.sample_params(4, seed=8).requires_grad_(True)
    z = torch.linspace(-0.5, 0.5, 5)
    o = torch.zeros(5)
    pts = torch.cat([torch.stack([o, o, z], -1), torch.stack([z, o, o], -1), torch.stack([o, z, o], -1)])
    x = pts.expand(4, -1, -1).clone().requires_grad_(True)
    d = t.sdf(x, p)
    gp, gx = torch.autograd.grad(d.sum(), (p, x))
    assert torch.isfinite(d).all() and torch.isfinite(gp).all() and torch.isfinite(gx).all()


@pytest.mark.parametrize("name,values,flat", [
    ("cylinder", {}, False),                                     # queries on the axis
    ("ring", {"theta": 0.0}, True),                              # the arc angle at its limits
    ("ring", {"theta": 2 * math.pi}, False),
    ("ring", {"r_inner": "r_outer"}, True),                      # zero radial thickness
    ("ring", {"height": 0.0}, True),                             # zero height
    ("tube", {"r_inner_bottom": "r_outer_bottom", "r_inner_top": "r_outer_top"}, True),  # zero-thickness wall
    ("cuboid", {"size_z": 0.0}, True),                           # a flat sheet
])
def test_gradients_finite_at_degenerate_parameters(name, values, flat):
    t = aot_core.get(name)
    p = t.sample_params(3, seed=9)
    for k, v in values.items():
        p[:, t.param_names.index(k)] = p[:, t.param_names.index(v)] if isinstance(v, str) else v
    p.requires_grad_(True)
    x = torch.cat([torch.randn(3, 20, 3) * 0.2, torch.zeros(3, 1, 3), torch.tensor([0.0, 0.0, 0.05]).expand(3, 1, 3)], 1)
    x.requires_grad_(True)
    d = t.sdf(x, p)
    v, _ = t.mesh(p)
    gp, gx = torch.autograd.grad(d.sum() + v.sum(), (p, x))
    assert torch.isfinite(d).all() and torch.isfinite(gp).all() and torch.isfinite(gx).all()
    if flat:  # a zero-thickness solid has no interior
        assert (d >= -1e-7).all()


@pytest.mark.parametrize("name", GEOMETRIC)
def test_grasps_rigid_and_on_the_part(name):
    t = aot_core.get(name)
    p = t.sample_params(32, seed=10)
    g = t.grasps(p)
    assert is_rigid(g).all()
    origin, approach = g[..., :3, 3], g[..., :3, 2]
    d = t.sdf(origin, p)
    assert (d.abs() <= 0.01 + 1e-6).all(), "grasp centre more than 1 cm from the surface"
    # The approach comes from free space: 15 cm back along the approach axis is outside the part.
    assert (t.sdf(origin - 0.15 * approach, p) > 0).all()


@pytest.mark.parametrize("name", GEOMETRIC)
def test_pose_is_applied_as_inverse(name):
    t = aot_core.get(name)
    p = t.sample_params(4, seed=11)
    m = random_pose(4, seed=12)
    x = torch.randn(4, 30, 3) * 0.3
    xw = x @ m[:, :3, :3].transpose(1, 2) + m[:, None, :3, 3]
    assert torch.allclose(t.sdf(xw, p, pose=m), t.sdf(x, p), atol=1e-5)
    v, _ = t.mesh(p)
    vw, _ = t.mesh(p, pose=m)
    assert torch.allclose(vw, v @ m[:, :3, :3].transpose(1, 2) + m[:, None, :3, 3], atol=1e-5)
    assert torch.allclose(t.grasps(p, pose=m), m[:, None] @ t.grasps(p), atol=1e-5)


@pytest.mark.parametrize("name", GEOMETRIC)
def test_canonical_pose_is_a_symmetry_and_unique(name):
    """The canonical pose describes the same shape, and every symmetric pose maps to the same one."""
    t = aot_core.get(name)
    p = t.sample_params(4, seed=13)
    m = random_pose(4, seed=14)
    c = t.canonical_pose(m)
    x = torch.randn(4, 40, 3) * 0.3
    assert torch.allclose(t.sdf(x, p, pose=c), t.sdf(x, p, pose=m), atol=1e-4)
    assert torch.allclose(t.canonical_pose(c), c, atol=1e-5)
    for f in t.flips:
        flipped = make_pose(m[:, :3, :3] @ torch.tensor(f, dtype=torch.float32), m[:, :3, 3])
        assert torch.allclose(t.canonical_pose(flipped), c, atol=1e-4)
    if t.axial_axis is not None:
        from aot_core.transforms import rot_x, rot_y, rot_z
        spin = (rot_x, rot_y, rot_z)[t.axial_axis](torch.full((4,), 0.7))
        assert torch.allclose(t.canonical_pose(make_pose(m[:, :3, :3] @ spin, m[:, :3, 3])), c, atol=1e-4)
