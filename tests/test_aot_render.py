"""Renderer: surface samples, single-view partial clouds with visibility, augmentations."""

from __future__ import annotations

import pytest
import torch

import aot_core

GEOMETRIC = aot_core.names(kind="geometric")


@pytest.mark.parametrize("name", GEOMETRIC)
def test_partial_cloud_on_surface_seeded_and_differentiable(name):
    t = aot_core.get(name)
    p = t.sample_params(4, seed=0).requires_grad_(True)
    cam = aot_core.random_cameras(t, p, seed=1)
    c = aot_core.render_partial(t, p, 512, cam, seed=3)
    assert c.shape == (4, 512, 3) and torch.isfinite(c).all()
    assert (t.sdf(c, p).abs() < 1e-4 * t.size(p)[:, None]).all()
    assert torch.equal(c, aot_core.render_partial(t, p, 512, cam, seed=3))
    assert not torch.equal(c, aot_core.render_partial(t, p, 512, cam, seed=4))
    g, = torch.autograd.grad(c.sum(), p)
    assert torch.isfinite(g).all() and g.abs().sum() > 0


def test_only_the_faces_towards_the_camera_are_seen():
    cube = aot_core.get("cuboid")
    p = torch.tensor([[0.2, 0.3, 0.4]])
    c = aot_core.render_partial(cube, p, 1024, torch.tensor([3.0, 0.0, 0.0]))
    assert torch.allclose(c[..., 0], torch.full((1, 1024), 0.1), atol=1e-6)  # the +x face only
    c = aot_core.render_partial(cube, p, 1024, torch.tensor([2.0, 2.0, 0.0]))
    assert (c[..., 0] > 0.1 - 1e-6).logical_or(c[..., 1] > 0.15 - 1e-6).all()
    assert (c[..., 0] > 0.1 - 1e-6).float().mean() > 0.2 and (c[..., 1] > 0.15 - 1e-6).float().mean() > 0.2


def test_occluded_parts_are_hidden():
    """Seen head-on, a drawer shows its front; the box behind it is hidden by the z-buffer."""
    drawer = aot_core.get("drawer")
    p = drawer.sample_params(4, seed=5)
    tf = drawer.columns(p)["front_thickness"][:, None]
    c = aot_core.render_partial(drawer, p, 1024, torch.tensor([4.0, 0.0, 0.0]))
    assert (c[..., 0] > -tf - 0.03).all()
    # From above, the inside of the box (its bottom) is visible.
    c = aot_core.render_partial(drawer, p, 1024, torch.tensor([-0.3, 0.0, 4.0]))
    bottom_top = -drawer.columns(p)["height"][:, None] / 2 + drawer.columns(p)["wall"][:, None]
    assert ((c[..., 2] - bottom_top).abs() < 1e-4).float().mean(1).min() > 0.2


def test_pose_moves_the_rendered_cloud():
    t = aot_core.get("knob")
    p = t.sample_params(2, seed=6)
    m = torch.eye(4).repeat(2, 1, 1)
    m[:, :3, 3] = torch.tensor([1.0, 2.0, 3.0])
    cam = torch.tensor([0.5, 0.0, 0.0])
    a = aot_core.render_partial(t, p, 256, cam, seed=0)
    b = aot_core.render_partial(t, p, 256, cam + torch.tensor([1.0, 2.0, 3.0]), pose=m, seed=0)
    assert torch.allclose(b - a, torch.tensor([1.0, 2.0, 3.0]).expand(2, 256, 3), atol=1e-5)


def test_padding_is_reported_and_bad_cameras_raise():
    t = aot_core.get("cuboid")
    p = torch.tensor([[0.2, 0.2, 0.2]])
    _, count = aot_core.render_partial(t, p, 256, torch.tensor([2.0, 0.0, 0.0]), return_count=True)
    assert count.item() >= 256
    _, count = aot_core.render_partial(t, p, 256, torch.tensor([2.0, 0.0, 0.0]), oversample=1.0, return_count=True)
    assert count.item() <= 256
    with pytest.raises(ValueError, match="camera"):
        aot_core.render_partial(t, p, 256, torch.tensor([0.0, 0.0, 0.0]))  # inside the box
    with pytest.raises(ValueError, match="camera_pos"):
        aot_core.render_partial(t, p, 256, torch.tensor([float("nan"), 0.0, 0.0]))


def test_random_cameras_frame_the_object():
    t = aot_core.get("panel")
    p = t.sample_params(64, seed=7)
    cam = aot_core.random_cameras(t, p, seed=8)
    size = t.size(p)
    d = cam.norm(dim=-1)  # the panel's bounding box is centred at the origin
    assert (d >= 2.0 * size + 0.2 - 1e-5).all() and (d <= 4.0 * size + 0.2 + 1e-5).all()
    assert (cam[:, 0] > 0).all()  # in front


def test_augment_noise_dropout_outliers():
    torch.manual_seed(0)
    x = torch.rand(4, 2000, 3)
    assert torch.equal(aot_core.augment(x), x)
    n = aot_core.augment(x, noise_std=0.01, seed=1)
    assert abs(float((n - x).std()) - 0.01) < 5e-4
    d = aot_core.augment(x, dropout=0.3, seed=2)
    assert d.shape == x.shape
    changed = (d != x).any(-1)
    assert abs(float(changed.float().mean()) - 0.3) < 0.03
    # Dropped points are copies of kept points of the same cloud.
    dist = torch.cdist(d, x, compute_mode="donot_use_mm_for_euclid_dist").amin(-1)
    assert (dist < 1e-6).all()
    o = aot_core.augment(x, outlier_ratio=0.1, seed=3)
    assert abs(float((o != x).any(-1).float().mean()) - 0.1) < 0.02
    assert (o >= -0.11).all() and (o <= 1.11).all()
    with pytest.raises(ValueError, match="NaN"):
        aot_core.augment(torch.full((1, 5, 3), float("nan")))
    with pytest.raises(ValueError, match="dropout"):
        aot_core.augment(x, dropout=1.0)
