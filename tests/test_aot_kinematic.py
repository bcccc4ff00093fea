"""Kinematic AOTs: revolute (Rodrigues) and prismatic motions, force directions, canonical encoding."""

from __future__ import annotations

import math

import pytest
import torch

import aot_core
from aot_core.transforms import euler_zyx, is_rigid, make_pose

REV, PRI = aot_core.get("revolute"), aot_core.get("prismatic")


def moved(t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    return x @ t[:, :3, :3].transpose(1, 2) + t[:, None, :3, 3]


def test_names_and_kind():
    assert aot_core.names(kind="kinematic") == ["prismatic", "revolute"]
    assert REV.kind == PRI.kind == "kinematic"


@pytest.mark.parametrize("k", [REV, PRI], ids=lambda k: k.name)
def test_transform_is_rigid_and_identity_at_zero(k):
    kp = k.sample_params(16, seed=0)
    q = torch.linspace(-1, 1, 16)
    assert is_rigid(k.transform(kp, q)).all()
    assert torch.allclose(k.transform(kp, torch.zeros(16)), torch.eye(4).expand(16, 4, 4), atol=1e-6)


def test_revolute_keeps_distances_to_axis_and_turns_by_q():
    kp = REV.sample_params(8, seed=1)
    q = torch.linspace(-3, 3, 8)
    x = torch.randn(8, 50, 3)
    y = moved(REV.transform(kp, q), x)
    a, piv = REV.axis(kp)[:, None], REV.pivot(kp)[:, None]

    def radial(p):
        r = p - piv
        return r - (r * a).sum(-1, keepdim=True) * a

    rx, ry = radial(x), radial(y)
    assert torch.allclose(rx.norm(dim=-1), ry.norm(dim=-1), atol=1e-5)  # distance to the axis
    assert torch.allclose(((x - piv) * a).sum(-1), ((y - piv) * a).sum(-1), atol=1e-5)  # height along it
    cos = (rx * ry).sum(-1) / (rx.norm(dim=-1) * ry.norm(dim=-1))
    assert torch.allclose(cos, torch.cos(q)[:, None].expand_as(cos), atol=1e-4)
    # Right-handed about the axis: (rx × ry) · a has the sign of sin q.
    s = (torch.cross(rx, ry, dim=-1) * a).sum(-1)
    assert (torch.sign(s) == torch.sign(torch.sin(q))[:, None]).all()


def test_prismatic_keeps_distances_within_the_part_and_moves_by_q():
    kp = PRI.sample_params(8, seed=2)
    q = torch.linspace(-0.5, 0.5, 8)
    x = torch.randn(8, 40, 3)
    y = moved(PRI.transform(kp, q), x)
    exact = "donot_use_mm_for_euclid_dist"
    assert torch.allclose(torch.cdist(x, x, compute_mode=exact), torch.cdist(y, y, compute_mode=exact), atol=1e-5)
    assert torch.allclose(y - x, (q[:, None] * PRI.axis(kp))[:, None].expand_as(x), atol=1e-6)


def test_revolute_force_is_unit_tangent_and_finite_on_axis():
    kp = REV.sample_params(8, seed=3)
    a, piv = REV.axis(kp)[:, None], REV.pivot(kp)[:, None]
    x = torch.randn(8, 30, 3)
    x = torch.cat([x, piv + 0.3 * a], 1)  # the last point lies on the axis
    u = REV.force_direction(kp, x)
    assert torch.allclose(u.norm(dim=-1), torch.ones(8, 31), atol=1e-5)
    assert ((u * a).sum(-1).abs() < 1e-5).all()  # perpendicular to the axis
    assert ((u[:, :-1] * (x[:, :-1] - piv)).sum(-1).abs() < 1e-4).all()  # perpendicular to the radius
    expected = torch.cross(a.expand_as(x[:, :-1]), x[:, :-1] - piv, dim=-1)
    assert torch.allclose(u[:, :-1], expected / expected.norm(dim=-1, keepdim=True), atol=1e-5)
    # Force at joint value q: the q = 0 direction carried along by the motion.
    q = torch.full((8,), 0.8)
    t = REV.transform(kp, q)
    assert torch.allclose(REV.force_direction(kp, x[:, :-1], q), moved(make_pose(t[:, :3, :3]), u[:, :-1]), atol=1e-5)
    # Finite gradients through the on-axis fallback.
    kpg = kp.clone().requires_grad_(True)
    xg = x.clone().requires_grad_(True)
    g = torch.autograd.grad(REV.force_direction(kpg, xg, q).sum(), (kpg, xg))
    assert all(torch.isfinite(v).all() for v in g)


def test_prismatic_force_is_the_direction():
    kp = PRI.sample_params(4, seed=4)
    u = PRI.force_direction(kp, torch.randn(4, 7, 3), torch.ones(4) * 0.1)
    assert torch.allclose(u, PRI.axis(kp)[:, None].expand(4, 7, 3))


@pytest.mark.parametrize("k", [REV, PRI], ids=lambda k: k.name)
def test_pose_conjugates_the_motion(k):
    kp = k.sample_params(4, seed=5)
    q = torch.tensor([0.1, -0.2, 0.3, 0.4])
    a = torch.tensor([0.3, -1.0, 2.0, 0.5])
    m = make_pose(euler_zyx(a, a * 0.5, -a), torch.randn(4, 3))
    x = torch.randn(4, 10, 3)
    xw = moved(m, x)
    assert torch.allclose(moved(k.transform(kp, q, pose=m), xw), moved(m, moved(k.transform(kp, q), x)), atol=1e-5)
    u = k.force_direction(kp, xw, q, pose=m)
    assert torch.allclose(u, moved(make_pose(m[:, :3, :3]), k.force_direction(kp, x, q)), atol=1e-5)


def test_revolute_encode_is_canonical():
    """A flipped axis with a negated range, and any pivot on the axis, encode the same parameters."""
    kp = REV.canonical_params(REV.sample_params(16, seed=6))
    a, piv = REV.axis(kp), REV.pivot(kp)
    c = REV.columns(kp)
    shifted = piv + torch.randn(16, 1) * a
    same = REV.encode(-a * 2.0, shifted, -c["upper"], -c["lower"])
    assert torch.allclose(same, kp, atol=1e-5)
    q = torch.linspace(-1, 1, 16)
    assert torch.allclose(REV.transform(same, q), REV.transform(kp, q), atol=1e-5)
    assert (REV.axis(kp)[:, 2] >= 0).all()


def test_prismatic_encode_flips_into_the_upper_hemisphere():
    d = torch.tensor([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    kp = PRI.encode(d, torch.tensor([-0.1, -0.2, 0.0]), torch.tensor([0.3, 0.0, 0.4]))
    assert torch.allclose(PRI.axis(kp), torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), atol=1e-6)
    c = PRI.columns(kp)
    assert torch.allclose(c["lower"], torch.tensor([-0.3, 0.0, -0.4])) and torch.allclose(c["upper"], torch.tensor([0.1, 0.2, 0.0]))
    # The motion is unchanged by the canonicalisation.
    q = torch.tensor([0.2, -0.1, 0.3])
    assert torch.allclose(PRI.transform(kp, -q)[:, :3, 3], q[:, None] * d, atol=1e-6)


def test_render_pair_moves_the_cloud_rigidly():
    geo = aot_core.get("panel")
    gp = geo.sample_params(4, seed=7)
    kp = PRI.encode(torch.tensor([[1.0, 0.0, 0.0]]).expand(4, 3), torch.full((4,), -0.5), torch.full((4,), 0.5))
    q = torch.full((4,), 0.2)
    cam = torch.tensor([3.0, -1.0, 1.5])
    before, after = PRI.render_pair(geo, gp, kp, q, 512, camera_pos=cam, seed=0)
    assert before.shape == after.shape == (4, 512, 3)
    assert torch.allclose(after.mean(1)[:, 0] - before.mean(1)[:, 0], torch.full((4,), 0.2), atol=0.03)
    moved_pose = PRI.transform(kp, q)
    assert (geo.sdf(after, gp, pose=moved_pose).abs() < 1e-4).all()
    assert (geo.sdf(before, gp).abs() < 1e-4).all()


def test_bad_joint_inputs_raise():
    kp = REV.sample_params(2, seed=8)
    with pytest.raises(ValueError, match="q"):
        REV.transform(kp, torch.zeros(3))
    with pytest.raises(ValueError, match="q"):
        REV.transform(kp, torch.tensor([0.0, float("nan")]))
    with pytest.raises(ValueError, match="points"):
        REV.force_direction(kp, torch.zeros(2, 5))
    bad = kp.clone()
    bad[0, REV.param_names.index("theta")] = 2.0  # below the equator
    with pytest.raises(ValueError, match="theta"):
        REV.transform(bad, torch.zeros(2))
    assert math.isclose(REV.specs[REV.param_names.index("theta")].high, math.pi / 2)
