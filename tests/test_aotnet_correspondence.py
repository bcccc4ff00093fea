"""The kinematic net's correspondence head: the closed-form joint, its training targets, gradients,
and weights with and without the head."""

import math

import torch

from agents.aotnet import data
from agents.aotnet.correspondence import joint_from_motion, rigid_motion
from agents.aotnet.encoder import EncoderConfig
from agents.aotnet.losses import correspondence_targets, kinematic_loss
from agents.aotnet.model import KinematicNet, checkpoint_payload, load_network, matched_joint

TINY = EncoderConfig.preset("tiny")


def _turn(axis, angle, pivot):
    """4x4 rotation by `angle` about the line (pivot, axis), all unbatched."""
    return data.joint_motion(torch.tensor([data.REVOLUTE]), axis[None], pivot[None], torch.tensor([angle]))[0]


def test_kabsch_and_screw_axis_recover_a_known_turn_and_ignore_zero_weight_points():
    g = torch.Generator().manual_seed(0)
    axis = torch.tensor([0.2, -0.4, 0.9])
    axis = axis / axis.norm()
    pivot = torch.tensor([0.5, 0.3, -0.2])
    motion = _turn(axis, 1.1, pivot)
    source = torch.randn(1, 40, 3, generator=g)
    target = source @ motion[:3, :3].T + motion[:3, 3]
    weight = torch.ones(1, 40)
    target[0, :5] += 3.0  # five wrong matches, weighted out
    weight[0, :5] = 0.0
    rot, shift = rigid_motion(source, target, weight)
    assert torch.allclose(rot[0], motion[:3, :3], atol=1e-4) and torch.allclose(shift[0], motion[:3, 3], atol=1e-4)
    got_axis, angle, got_pivot = joint_from_motion(rot, shift)
    assert torch.allclose(got_axis[0], axis, atol=1e-4) and abs(float(angle[0]) - 1.1) < 1e-4
    # The pivot lies on the true axis line, at its point nearest the origin.
    foot = pivot - (pivot @ axis) * axis
    assert torch.allclose(got_pivot[0], foot, atol=1e-3)
    # The opposite turn gives the opposite axis (the sign says which way the part turned).
    back = _turn(axis, -0.7, pivot)
    axis_back, angle_back, _ = joint_from_motion(back[None, :3, :3], back[None, :3, 3])
    assert torch.allclose(axis_back[0], -axis, atol=1e-4) and abs(float(angle_back[0]) - 0.7) < 1e-4


def test_a_reflection_is_never_returned():
    g = torch.Generator().manual_seed(1)
    source = torch.randn(2, 30, 3, generator=g)
    target = source * torch.tensor([1.0, 1.0, -1.0])  # a mirror image
    rot, _ = rigid_motion(source, target, torch.ones(2, 30))
    assert torch.allclose(torch.det(rot), torch.ones(2), atol=1e-5)


def test_targets_move_the_parts_centres_by_the_joint_and_keep_static_ones():
    torch.manual_seed(0)
    b = data.kinematic_batch(6, 4)
    out = KinematicNet(TINY)(b.initial, b.final)
    t = correspondence_targets(out, b)
    target, moving, valid = t["target"], t["moving"], t["valid"]
    centre, scale = out["centre"][:, None], out["scale"][:, None, None]
    world0 = centre + scale * out["centres0"]
    world1 = centre + scale * target
    motion = data.joint_motion(b.kind, b.axis, b.pivot, b.amount)
    moved = torch.einsum("bij,bgj->bgi", motion[:, :3, :3], world0) + motion[:, None, :3, 3]
    assert moving.any() and valid.float().mean() > 0.7
    assert torch.allclose(world1[moving], moved[moving], atol=1e-5)
    assert torch.allclose(world1[~moving], world0[~moving], atol=1e-5)
    # Moving centres lie on the clean part render, static ones on the static surface.
    to_part = torch.cdist(world0, b.part_initial).min(-1).values
    assert float(to_part[moving & valid].max()) < 0.01
    # Most moved centres land where the final view has points (a turn shows some other faces).
    final = (b.final - centre) / scale
    near = torch.cdist(target, final).min(-1).values
    assert bool((t["visible"] == (near < 0.1)).all()) and float(t["visible"][moving & valid].float().mean()) > 0.5


def test_match_loss_is_zero_for_true_matches_and_trains_head_and_encoder():
    torch.manual_seed(0)
    b = data.kinematic_batch(4, 2)
    net = KinematicNet(TINY)
    out = net(b.initial, b.final)
    t = correspondence_targets(out, b)
    target, moving = t["target"], t["moving"]
    sure = lambda label: (label.float() * 2 - 1) * 1e4  # noqa: E731
    perfect = dict(out, matched=target, moving_logit=sure(moving), visible_logit=sure(t["visible"]),
                   match_logits=torch.nn.functional.one_hot(t["nearest"], out["centres1"].shape[1]).float() * 1e4)
    _, terms = kinematic_loss(perfect, b)
    for name in ("match_l2", "match_ce", "moving_bce", "visible_bce"):
        assert float(terms[name]) < 1e-6, name
    _, terms = kinematic_loss(out, b)
    (terms["match_l2"] + terms["match_ce"] + terms["moving_bce"] + terms["visible_bce"]).backward()
    for module in (net.correspondence.decoder, net.correspondence.query, net.correspondence.offset,
                   net.correspondence.moving, net.correspondence.visible, net.encoder):
        assert sum(float(p.grad.abs().sum()) for p in module.parameters() if p.grad is not None) > 0
    # The joint solved from true matches is the true joint (revolute rows).
    rev = b.kind == data.REVOLUTE
    assert rev.any()
    solved = matched_joint(out["centres0"], target, moving.float(), out["centre"], out["scale"])
    err = torch.rad2deg(torch.acos((solved["matched_axis"][rev] * b.axis[rev]).sum(-1).clamp(-1, 1)))
    assert float(err.max()) < 0.5
    assert torch.allclose(solved["matched_amount"][rev, 0], b.amount[rev], atol=1e-3)


def test_weights_without_the_head_still_load_and_new_ones_keep_it(tmp_path):
    torch.manual_seed(0)
    old = KinematicNet(TINY, correspondence=False)
    payload = checkpoint_payload(old)
    del payload["correspondence"]  # as written before the head existed
    torch.save(payload, tmp_path / "old.pt")
    loaded = load_network(tmp_path / "old.pt")
    assert loaded.correspondence is None and "matched" not in loaded(torch.randn(1, 300, 3), torch.randn(1, 300, 3))
    new = KinematicNet(TINY)
    torch.save(checkpoint_payload(new), tmp_path / "new.pt")
    again = load_network(tmp_path / "new.pt")
    x0, x1 = torch.randn(1, 300, 3), torch.randn(1, 300, 3)
    with torch.no_grad():
        a, b = new.eval()(x0, x1), again(x0, x1)
    assert torch.allclose(a["matched_axis"], b["matched_axis"]) and not math.isnan(float(a["matched_amount"].sum()))


def test_a_correspondence_nets_estimates_are_its_matched_joint_and_perception_takes_the_likelier():
    from agents.aotnet.perceive import _kinematics, network_joints
    torch.manual_seed(0)
    b = data.kinematic_batch(1, 5)
    net = KinematicNet(TINY).eval()
    joints = network_joints(net, b.initial[0], b.final[0])
    with torch.no_grad():
        out = net(b.initial, b.final)  # 2048 points each, as perception resamples them
    rev, pri = joints["revolute"], joints["prismatic"]
    assert torch.allclose(rev.axis, out["matched_axis"][0], atol=1e-5)
    assert torch.allclose(rev.pivot, out["matched_pivot"][0], atol=1e-5)
    assert abs(rev.range_estimate - float(out["matched_amount"][0, 0])) < 1e-5
    assert torch.allclose(pri.axis, out["matched_direction"][0], atol=1e-5) and pri.pivot is None
    assert abs(rev.confidence + pri.confidence - 1) < 1e-5
    assert _kinematics(net, b.initial[0], b.final[0]).template == max(joints.values(), key=lambda k: k.confidence).template
    old = network_joints(KinematicNet(TINY, correspondence=False).eval(), b.initial[0], b.final[0])
    assert old["revolute"].axis.shape == (3,)  # an estimator-only net answers from its estimator
