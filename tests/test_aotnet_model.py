"""AOTNet's networks and losses: shapes, the paper's config, and Point2Mesh gradients."""

import pytest
import torch
from torch import nn

from agents.aotnet import data
from agents.aotnet.encoder import EncoderConfig, PointEncoder, farthest_point_sample
from agents.aotnet.losses import geometric_loss, kinematic_loss
from agents.aotnet.mlp import mlp
from agents.aotnet.model import GeometricNet, KinematicNet

TINY = EncoderConfig.preset("tiny")


def test_paper_preset_is_the_papers_point_bert():
    c = EncoderConfig.preset("paper")
    assert (c.points, c.groups, c.group_size, c.depth, c.heads) == (2048, 128, 32, 12, 6)
    d = EncoderConfig.preset("default")
    assert d.depth < c.depth and d.points < c.points


def test_every_mlp_has_three_linear_layers_with_relu():
    m = mlp(5, 7, 2)
    assert [type(x) for x in m] == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear]
    net = GeometricNet(TINY)
    assert all(sum(isinstance(x, nn.Linear) for x in s) == 3
               for s in net.modules() if isinstance(s, nn.Sequential))


def test_farthest_point_sampling_matches_a_loop_reference():
    x = torch.randn(2, 50, 3, generator=torch.Generator().manual_seed(0))
    idx = farthest_point_sample(x, 8)
    for b in range(2):
        chosen = [0]
        for _ in range(7):
            d = torch.cdist(x[b], x[b, chosen]).min(1).values
            chosen.append(int(d.argmax()))
        assert idx[b].tolist() == chosen


def test_encoder_and_network_shapes():
    enc = PointEncoder(TINY)
    assert enc(torch.randn(3, 500, 3)).shape == (3, enc.out_dim)
    g = GeometricNet(TINY)
    out = g(torch.randn(3, 700, 3))
    t, k = len(g.names), data.max_params()
    assert out["logits"].shape == (3, t) and out["params"].shape == (3, t, k) and out["pose"].shape == (3, t, 4, 4)
    rot = out["pose"][..., :3, :3]
    assert torch.allclose(rot @ rot.transpose(-1, -2), torch.eye(3).expand_as(rot), atol=1e-4)
    kn = KinematicNet(TINY)
    out = kn(torch.randn(3, 300, 3), torch.randn(3, 400, 3))
    assert out["logits"].shape == (3, 2) and out["axis"].shape == (3, 3) and out["pivot"].shape == (3, 3)
    assert torch.allclose(out["axis"].norm(dim=-1), torch.ones(3), atol=1e-5)


def test_point2mesh_term_alone_backpropagates_into_the_estimator():
    torch.manual_seed(0)
    net = GeometricNet(TINY)
    batch = data.geometric_batch(4, 0)
    _, terms = geometric_loss(net(batch.cloud), batch, net.names)
    terms["point2mesh"].backward()
    for est in net.heads.estimators:
        present = (batch.template_id == net.names.index(est.name)).any()
        grads = [p.grad for p in est.parameters()]
        if present:
            assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0
    assert float(sum(p.grad.abs().sum() for p in net.encoder.parameters() if p.grad is not None)) > 0


def _perfect_kinematic_output(b):
    """What a perfect kinematic net would output on batch b."""
    centre = b.initial.mean(1)
    scale = (b.initial - centre[:, None]).pow(2).sum(-1).mean(-1).sqrt()
    return {"logits": torch.nn.functional.one_hot(b.kind, 2).float() * 1e4, "axis": b.axis,
            "direction": b.axis, "pivot_normalized": (b.pivot - centre) / scale[:, None],
            "amount": torch.stack([b.amount, b.amount], -1), "centre": centre, "scale": scale}


def test_kinematic_loss_is_zero_for_a_perfect_prediction_and_positive_otherwise():
    b = data.kinematic_batch(6, 0)
    perfect = _perfect_kinematic_output(b)
    total, terms = kinematic_loss(perfect, b)
    assert float(total) < 1e-4
    wrong = dict(perfect, axis=-b.axis, direction=-b.axis)
    _, terms = kinematic_loss(wrong, b)
    assert float(terms["axis_cos"]) > 1.9 or float(terms["direction_cos"]) > 1.9


def test_the_line_axis_loss_ignores_the_sign_and_its_gradient_turns_the_axis_onto_the_line():
    b = data.kinematic_batch(8, 3)
    rev = b.kind == data.REVOLUTE
    assert rev.any() and (~rev).any()
    out = _perfect_kinematic_output(b)
    flipped = dict(out, axis=-b.axis)
    _, signed = kinematic_loss(flipped, b, "signed")
    _, line = kinematic_loss(flipped, b, "line")
    assert float(signed["axis_cos"]) > 1.99 and float(line["axis_cos"]) < 1e-6  # the flip costs nothing as a line
    # An axis 60 degrees off the line (either sign): one gradient step on the line term alone
    # brings it closer to the line from both sides.
    helper = torch.linalg.cross(b.axis, torch.tensor([[0.3, -0.5, 0.81]]).expand_as(b.axis))
    helper = helper / helper.norm(dim=-1, keepdim=True)
    for sign in (1.0, -1.0):
        off = (sign * 0.5 * b.axis + 0.866 * helper).requires_grad_(True)
        _, terms = kinematic_loss(dict(out, axis=off), b, "line")
        terms["axis_cos"].backward()
        assert off.grad[rev].abs().sum() > 0 and float(off.grad[~rev].abs().sum()) == 0  # revolute rows only
        stepped = (off - 0.5 * off.grad).detach()
        stepped = stepped / stepped.norm(dim=-1, keepdim=True)
        before = (off.detach() * b.axis).sum(-1).abs()
        after = (stepped * b.axis).sum(-1).abs()
        assert bool((after[rev] > before[rev]).all())
    with pytest.raises(ValueError, match="axis_loss"):
        kinematic_loss(out, b, "unsigned")
