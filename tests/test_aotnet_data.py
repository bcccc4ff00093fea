"""AOTNet's synthetic data: seeded, reproducible, correctly labelled."""

import torch

from agents.aotnet import aot_adapter as aot
from agents.aotnet import data


CLEAN = data.DataConfig(noise_std=0.0, dropout_max=0.0, outlier_max=0.0, static_surface_prob=0.0)


def _sdf(names, tid, params, pose, cloud):
    """(B, P) signed distance of each cloud point to its own instance."""
    out = torch.zeros(cloud.shape[:2])
    for i, name in enumerate(names):
        rows = tid == i
        if rows.any():
            k = aot.template(name).num_params
            out[rows] = aot.template(name).sdf(cloud[rows], params[rows, :k], pose=pose[rows])
    return out


def test_batches_are_seeded_and_reproducible():
    a, b, c = data.geometric_batch(6, 3), data.geometric_batch(6, 3), data.geometric_batch(6, 4)
    assert torch.equal(a.cloud, b.cloud) and torch.equal(a.params, b.params)
    assert not torch.equal(a.cloud, c.cloud)
    k1, k2 = data.kinematic_batch(6, 3), data.kinematic_batch(6, 3)
    assert torch.equal(k1.initial, k2.initial) and torch.equal(k1.axis, k2.axis)


def test_stream_batch_i_is_independent_of_where_the_stream_started():
    full = data.stream("kinematic", 2, seed=5)
    next(full)
    second = next(full)
    restarted = next(data.stream("kinematic", 2, seed=5, start=1))
    assert torch.equal(second.initial, restarted.initial)
    ranks = {data.batch_seed(5, i, r, 2) for i in range(10) for r in range(2)}
    assert len(ranks) == 20  # no two (batch, rank) pairs share a seed


def test_geometric_batch_shapes_and_labels():
    b = data.geometric_batch(8, 0)
    k = data.max_params()
    assert b.cloud.shape == (8, 2048, 3) and b.cloud.dtype == torch.float32
    assert b.params.shape == (8, k) and b.param_mask.shape == (8, k) and b.pose.shape == (8, 4, 4)
    names = aot.geometric_names()
    for i in range(8):
        name = names[int(b.template_id[i])]
        lo, hi = aot.param_range(name)
        n = lo.numel()
        assert int(b.param_mask[i].sum()) == n
        assert (b.params[i, :n] >= lo - 1e-6).all() and (b.params[i, :n] <= hi + 1e-6).all()
    rot = b.pose[:, :3, :3]
    assert torch.allclose(rot @ rot.transpose(1, 2), torch.eye(3).expand(8, 3, 3), atol=1e-5)


def test_clean_geometric_render_lies_on_the_labelled_surface():
    b = data.geometric_batch(8, 1, CLEAN)
    d = _sdf(aot.geometric_names(), b.template_id, b.params, b.pose, b.cloud)
    assert d.abs().max() < 1e-3


def test_augmentation_moves_a_minority_of_points_off_the_surface():
    b = data.geometric_batch(8, 1)
    d = _sdf(aot.geometric_names(), b.template_id, b.params, b.pose, b.cloud).abs()
    on_surface = (d < 0.01).float().mean(1)
    assert (on_surface > 0.6).all() and (on_surface < 1.0).any()


def test_kinematic_labels_reproduce_the_motion():
    """Undoing the labelled joint motion maps the final cloud back onto the instance's surface."""
    b = data.kinematic_batch(8, 2, CLEAN)
    assert (b.kind == data.REVOLUTE).any() and (b.kind == data.PRISMATIC).any()
    assert torch.allclose(b.axis.norm(dim=-1), torch.ones(8), atol=1e-5)
    motion = data.joint_motion(b.kind, b.axis, torch.where(b.kind[:, None] == data.REVOLUTE, b.pivot, 0 * b.pivot),
                               b.amount)
    names = aot.geometric_names()
    assert _sdf(names, b.template_id, b.params, motion @ b.pose, b.final).abs().max() < 1e-3
    assert _sdf(names, b.template_id, b.params, b.pose, b.initial).abs().max() < 1e-3
    # The pivot label is the axis point closest to the initial centroid.
    rev = b.kind == data.REVOLUTE
    to_centre = b.initial.mean(1) - b.pivot
    assert ((to_centre * b.axis).sum(-1)[rev].abs() < 1e-4).all()
