"""Visibility-aware segmentation and the joint fit, on a rendered cabinet whose door or drawer opens.

The scene is a box open at the front, seen from an elevated camera in front of it, with a door
hinged at its left edge (it swings 100 degrees towards the camera) or a drawer (pulled 30 cm out).
A small z-buffer keeps only the points the camera sees, as a depth camera would.
"""

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
import torch

from agents.aotnet import joint_fit, parallel
from agents.aotnet.joint_fit import (VIEW_EVIDENCE, HiddenView, JointFit, ViewDepth, fit_hidden_translation,
                                    fit_joint, hidden_rotation_cost, land_motion, trimmed_chamfer)
from agents.aotnet.segment import segment_moving

EYE = np.array([-1.3, 0.5, 1.1])
HINGE = np.array([0.0, -0.3, 0.0])  # the door's hinge line: through here, along +z
DENSITY = 3  # surface samples per z-buffer bin: enough that nothing shows through a plate


def _plane(rng, origin, u, v, n):
    """DENSITY x n points uniformly on the parallelogram origin + [0,1] u + [0,1] v."""
    a, b = rng.random((2, DENSITY * n, 1))
    return origin + a * u + b * v


def _cabinet(rng):
    """The static body: top, back, floor and side walls of a 0.4 x 0.6 x 0.6 m box open at x = 0."""
    x, y, z = np.eye(3)
    return np.concatenate([
        _plane(rng, np.array([0, -0.3, 0.6]), 0.4 * x, 0.6 * y, 3000),  # top
        _plane(rng, np.array([0.38, -0.3, 0]), 0.6 * y, 0.6 * z, 3000),  # inside back wall
        _plane(rng, np.array([0, -0.3, 0.02]), 0.38 * x, 0.6 * y, 2000),  # inside floor
        _plane(rng, np.array([0, -0.28, 0]), 0.38 * x, 0.6 * z, 2000),  # inside left wall
        _plane(rng, np.array([0, 0.28, 0]), 0.38 * x, 0.6 * z, 2000),  # inside right wall
        _plane(rng, np.array([0, 0.3, 0]), 0.4 * x, 0.6 * z, 2000),  # outside right wall
    ])


def _door(rng, angle):
    """A 2 cm slab covering the front, rotated by angle about the hinge line (+z)."""
    x, y, z = np.eye(3)
    pts = np.concatenate([_plane(rng, np.array([-0.02, -0.3, 0]), 0.6 * y, 0.6 * z, 4000),
                          _plane(rng, np.array([0.0, -0.3, 0]), 0.6 * y, 0.6 * z, 4000),
                          _plane(rng, np.array([-0.02, 0.3, 0]), 0.02 * x, 0.6 * z, 400)])
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return (pts - HINGE) @ r.T + HINGE


def _drawer(rng, out):
    """A drawer (front plate and sides) filling the box, pulled out by `out` m along -x."""
    x, y, z = np.eye(3)
    pts = np.concatenate([_plane(rng, np.array([-0.02, -0.28, 0.02]), 0.56 * y, 0.56 * z, 4000),  # front
                          _plane(rng, np.array([0.0, -0.27, 0.05]), 0.35 * x, 0.54 * y, 2000),  # bottom
                          _plane(rng, np.array([0.0, -0.27, 0.05]), 0.35 * x, 0.5 * z, 1500),  # left side
                          _plane(rng, np.array([0.0, 0.27, 0.05]), 0.35 * x, 0.5 * z, 1500)])  # right side
    return pts - out * x


def _render(parts, rng, n=2048, bins=60, eye=EYE):
    """The points of the scene (list of (K, 3)) the camera at `eye` sees, resampled to n: (cloud (n, 3),
    is part index (n,)). Per angular bin, the nearest point and those within 1 cm behind it survive."""
    pts = np.concatenate(parts)
    label = np.concatenate([np.full(len(p), i) for i, p in enumerate(parts)])
    rel = pts - eye
    depth = np.linalg.norm(rel, axis=1)
    d = rel / depth[:, None]
    az, el = np.arctan2(d[:, 1], d[:, 0]), np.arcsin(d[:, 2])
    key = (np.digitize(az, np.linspace(az.min(), az.max(), bins)) * (bins + 2)
           + np.digitize(el, np.linspace(el.min(), el.max(), bins)))
    nearest = {}
    for k, z in zip(key, depth):
        nearest[k] = min(nearest.get(k, np.inf), z)
    keep = depth <= np.array([nearest[k] for k in key]) + 0.01
    idx = rng.choice(np.flatnonzero(keep), n, replace=True)
    return torch.as_tensor(pts[idx], dtype=torch.float32), label[idx]


@lru_cache(maxsize=None)  # each scene renders once per session
def _scene(kind, seed=0):
    rng = np.random.default_rng(seed)
    body = _cabinet(rng)
    if kind == "door":
        before, after = _door(rng, 0.0), _door(rng, 1.75)
    else:
        before, after = _drawer(rng, 0.0), _drawer(rng, 0.3)
    c0, l0 = _render([body, before], rng)
    c1, l1 = _render([body, after], rng)
    return c0, c1, torch.as_tensor(l0 == 1), torch.as_tensor(l1 == 1)


def _precision(mask, truth):
    return float((mask & truth).sum() / mask.sum().clamp(min=1))


def test_with_the_camera_position_revealed_and_hidden_static_surfaces_are_not_the_part():
    c0, c1, part0, part1 = _scene("door")
    eye = torch.as_tensor(EYE, dtype=torch.float32)
    blind, seeing = segment_moving(c0, c1), segment_moving(c0, c1, eye)
    # Without the camera the revealed cabinet interior looks like the door's final placement.
    assert _precision(blind.final_mask, part1) < 0.7
    assert _precision(seeing.final_mask, part1) > 0.95
    assert _precision(seeing.initial_mask, part0) > 0.95
    assert seeing.final_mask.sum() > 0.5 * part1.sum()  # and most of the door is still found
    # The points that moved without changing are seen where the initial view saw nothing (the
    # door's swung-out edge against the background): all on the door.
    unchanged = seeing.final_mask & ~seeing.changed_final
    assert unchanged.any() and bool((unchanged <= part1).all())


def _knob(rng, centre):
    """A 6 cm cube's front and three sides, standing 3 cm proud of the wall at x = 0, sampled as
    densely as the wall (a handle in the env's clouds is as sparse as the door around it)."""
    x, y, z = np.eye(3)
    o = centre - 0.03
    return np.concatenate([_plane(rng, o, 0.06 * y, 0.06 * z, 60), _plane(rng, o, 0.03 * x, 0.06 * z, 30),
                           _plane(rng, o + 0.06 * y, 0.03 * x, 0.06 * z, 30),
                           _plane(rng, o + 0.06 * z, 0.03 * x, 0.06 * y, 30)])


@pytest.mark.parametrize("seed", [0, 1])
def test_a_part_that_stood_in_the_other_views_free_space_moved_though_a_surface_lies_near(seed):
    # The wall behind the knob lies within the changed test's radius (3 local spacings) of the knob's
    # front, so no knob point "changed"; but each was seen where the other view saw free space in
    # front of the wall, which a static point cannot be.
    y, z = np.eye(3)[1:]
    rng = np.random.default_rng(seed)
    wall = _plane(rng, np.array([0.0, -0.3, 0.0]), 0.6 * y, 0.6 * z, 6000)
    c0, l0 = _render([wall, _knob(rng, np.array([0.0, -0.1, 0.3]))], rng)
    c1, l1 = _render([wall, _knob(rng, np.array([0.0, 0.15, 0.3]))], rng)
    knob0, knob1 = torch.as_tensor(l0 == 1), torch.as_tensor(l1 == 1)
    seg = segment_moving(c0, c1, torch.as_tensor(EYE, dtype=torch.float32))
    assert (seg.changed_initial & knob0).sum() < 0.25 * knob0.sum()
    assert (seg.changed_final & knob1).sum() < 0.25 * knob1.sum()
    for mask, truth in ((seg.initial_mask, knob0), (seg.final_mask, knob1)):
        assert (mask & truth).sum() > 0.6 * truth.sum()
        assert _precision(mask, truth) == 1.0  # and not one wall point


def test_a_part_seen_where_the_other_view_saw_nothing_moved_though_a_static_part_lies_near():
    # A double door's left leaf with its knob swings out of view; the right leaf's knob, 1 cm
    # away, lies within the changed test's radius of the left knob, so few left-knob points
    # "changed". But the final view sees nothing along their rays (the doorway is empty), which
    # a static point, seen again where it was, cannot be. (Without that: 6 of the knob's 32 points.)
    y, z = np.eye(3)[1:]
    rng = np.random.default_rng(1)
    left = _plane(rng, np.array([0.0, -0.3, 0.0]), 0.3 * y, 0.6 * z, 3000)
    right = _plane(rng, np.array([0.0, 0.0, 0.0]), 0.3 * y, 0.6 * z, 3000)
    knob_right = _knob(rng, np.array([0.0, 0.035, 0.3]))
    c0, l0 = _render([left, _knob(rng, np.array([0.0, -0.035, 0.3])), right, knob_right], rng)
    c1, _ = _render([right, knob_right], rng)
    knob0, leaf0 = torch.as_tensor(l0 == 1), torch.as_tensor(l0 <= 1)
    seg = segment_moving(c0, c1, torch.as_tensor(EYE, dtype=torch.float32))
    assert (seg.changed_initial & knob0).sum() < 0.25 * knob0.sum()
    assert (seg.initial_mask & knob0).sum() > 0.6 * knob0.sum()
    assert (seg.initial_mask & leaf0).sum() > 0.9 * leaf0.sum()
    assert _precision(seg.initial_mask, leaf0) == 1.0  # the left leaf and its knob only


def test_the_initial_part_is_recovered_where_its_moved_back_points_land_not_around_them():
    # A plate on a grid of 1 cm spacing: the part (x < 0.1) slid 0.5 m along y and hid its initial
    # placement from segmentation. Moving its final points back lands them on the part's own
    # initial points; the static grid beside it, 1 to 3 spacings off, is not taken in (landing
    # within the changed test's radius of 3 spacings took that rim, where grasps then landed).
    from agents.aotnet.perceive import recover_initial_part

    g = torch.stack(torch.meshgrid(torch.arange(30) * 0.01, torch.arange(20) * 0.01, indexing="ij"), -1).reshape(-1, 2)
    initial = torch.cat([g, torch.zeros(len(g), 1)], 1)
    part = initial[:, 0] < 0.095
    final = torch.cat([initial[part] + torch.tensor([0.0, 0.5, 0.0]), initial[~part]])
    mask1 = torch.zeros(len(final), dtype=torch.bool)
    mask1[: int(part.sum())] = True
    fit = JointFit("prismatic", torch.tensor([0.0, 1.0, 0.0]), None, 0.502, 0.0, True)  # 2 mm off
    nothing = torch.zeros(len(initial), dtype=torch.bool)
    spacing = torch.full((len(initial),), 0.01)
    recovered = recover_initial_part(initial, final, nothing, mask1, nothing, fit, spacing, radius=0.03)
    assert recovered.equal(part)


def _line_distance(p, origin, axis):
    d = p - origin
    return float(np.linalg.norm(d - (d @ axis) * axis))


def test_the_door_fit_finds_the_hinge_not_the_symmetric_flip():
    c0, c1, _, _ = _scene("door")
    seg = segment_moving(c0, c1, torch.as_tensor(EYE, dtype=torch.float32))
    best, fits = fit_joint(c0[seg.initial_mask], c1[seg.final_mask], c0)
    assert best.kind == "revolute", fits
    assert abs(float(best.axis[2])) > math.cos(math.radians(15))  # the evaluator's axis tolerance
    # Within the evaluator's 10 cm (the flip's axis would be ~0.4 m off); the camera sees the door's
    # inner face once open, 2 cm behind the outer one it saw closed, which biases the pivot a little.
    assert _line_distance(best.pivot.numpy(), HINGE, np.array([0.0, 0.0, 1.0])) < 0.1
    assert best.amount == pytest.approx(1.75, abs=0.25)
    # Positive motion opens: the free edge of the door comes towards the camera (-x).
    edge = torch.tensor([[-0.02, 0.3, 0.3]])
    assert float(best.move(edge)[0, 0]) < -0.3


def _bucket_handle(rng, angle=0.0, n=300):
    """A bucket's handle: a half-ring of radius 0.15 m, 1 cm thick, through its hinge points
    (0, +-0.15, 0), turned by `angle` about their axis (+y) from standing up (+z). (n, 3) float32."""
    t = rng.uniform(0, math.pi, n)
    r = 0.15 + rng.normal(0, 0.004, n)
    ring = np.stack([rng.normal(0, 0.004, n), r * np.cos(t), r * np.sin(t)], 1)
    c, s = math.cos(angle), math.sin(angle)
    turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about +y
    return torch.as_tensor(ring @ turn.T, dtype=torch.float32)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_handle_that_swings_past_the_largest_start_angle_is_followed_to_its_full_turn(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    before, after = _bucket_handle(rng), _bucket_handle(rng, angle=2.6)
    best, _ = fit_joint(before, after, before)
    y = np.array([0.0, 1.0, 0.0])
    assert best.kind == "revolute" and abs(float(best.axis[1])) > math.cos(math.radians(10))
    assert best.amount == pytest.approx(2.6, abs=0.2)
    assert _line_distance(best.pivot.numpy(), np.zeros(3), y) < 0.015
    # Without going on from the best fit (`_continue_turn`), the descent stops near 2 rad, and the
    # pivot that makes up for the shortfall lies 4-6 cm off the hinge.
    monkeypatch.setattr(joint_fit, "TURN_CONTINUE_FRACTION", math.inf)
    short, _ = fit_joint(before, after, before)
    assert short.amount < 2.2 and _line_distance(short.pivot.numpy(), np.zeros(3), y) > 0.03


@pytest.mark.parametrize("turned_cost, unturned_cost, expected", [
    (0.70, 0.95, "turned"),  # under the margin (0.75 of the slide's 1.0): the further turn stands
    (0.90, 0.95, "unturned"),  # over it: the fit without the further turn stands for revolute, and wins
    (0.90, 1.05, "slide"),  # neither beats the slide
])
def test_a_further_turn_must_beat_the_slide_by_the_margin_else_the_unturned_fit_stands(
        turned_cost, unturned_cost, expected, monkeypatch):
    z, y = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([0.0, 1.0, 0.0])
    unturned = JointFit("revolute", z, torch.zeros(3), 1.8, unturned_cost, False)
    fits = {"revolute": replace(unturned, amount=2.6, cost=turned_cost, unturned=unturned),
            "prismatic": JointFit("prismatic", y, None, 0.3, 1.0, False)}
    monkeypatch.setattr(joint_fit, "fit_template", lambda kind, *args, **kwargs: fits[kind])
    best, chosen = fit_joint(torch.zeros(30, 3), torch.zeros(30, 3), torch.zeros(30, 3))
    assert {"turned": fits["revolute"], "unturned": unturned, "slide": fits["prismatic"]}[expected] is best
    assert chosen["revolute"] is (fits["revolute"] if expected == "turned" else unturned)


def test_the_fit_runs_under_no_grad_as_inside_a_torchrl_collector():
    c0, c1, _, _ = _scene("door")
    seg = segment_moving(c0, c1, torch.as_tensor(EYE, dtype=torch.float32))
    args = (c0[seg.initial_mask], c1[seg.final_mask], c0)
    with torch.no_grad():
        quiet, _ = fit_joint(*args)
    best, _ = fit_joint(*args)
    assert quiet.kind == best.kind and torch.equal(quiet.axis, best.axis) and quiet.cost == best.cost


def test_the_templates_fitted_in_two_threads_are_those_fitted_one_after_the_other(monkeypatch):
    c0, c1, _, _ = _scene("door")
    seg = segment_moving(c0, c1, torch.as_tensor(EYE, dtype=torch.float32))
    args = (c0[seg.initial_mask], c1[seg.final_mask], c0)
    monkeypatch.setattr(parallel, "PARALLEL", True)
    threaded = joint_fit.fit_templates(*args)
    monkeypatch.setattr(parallel, "PARALLEL", False)
    alone = joint_fit.fit_templates(*args)
    for kind in ("revolute", "prismatic"):
        a, b = threaded[kind], alone[kind]
        assert a.kind == b.kind == kind and a.cost == b.cost and a.amount == b.amount
        assert torch.equal(a.axis, b.axis) and (a.pivot is None or torch.equal(a.pivot, b.pivot))


def test_a_drawer_that_hides_its_own_front_is_fitted_backwards_as_a_slide():
    c0, c1, _, _ = _scene("drawer")
    seg = segment_moving(c0, c1, torch.as_tensor(EYE, dtype=torch.float32))
    best, fits = fit_joint(c0[seg.initial_mask], c1[seg.final_mask], c0)
    assert best.kind == "prismatic", fits
    assert float(best.axis[0]) < -math.cos(math.radians(15))
    assert best.amount == pytest.approx(0.3, rel=0.25)


def test_with_the_camera_the_drawer_is_refitted_to_the_view_and_still_slides_out():
    c0, c1, _, _ = _scene("drawer")
    eye = torch.as_tensor(EYE, dtype=torch.float32)
    seg = segment_moving(c0, c1, eye)
    best, fits = fit_joint(c0[seg.initial_mask], c1[seg.final_mask], c0, eye=eye)
    assert best.kind == "prismatic" and best.backward, fits
    assert float(best.axis[0]) < -math.cos(math.radians(15))
    assert best.amount == pytest.approx(0.3, rel=0.15)


def _wall_and_box(seed=0):
    """A wall the camera sees (x = 0, facing -x) and the visible faces of a box pulled 0.3 m out of it."""
    g = torch.Generator().manual_seed(seed)

    def plane(origin, u, v, n):
        a, b = torch.rand(2, n, 1, generator=g)
        return torch.tensor(origin) + a * torch.tensor(u) + b * torch.tensor(v)

    wall = plane([0.0, -0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], 2000)
    box = torch.cat([plane([-0.3, -0.2, 0.3], [0.0, 0.4, 0.0], [0.0, 0.0, 0.3], 300),  # front
                     plane([-0.3, -0.2, 0.6], [0.3, 0.0, 0.0], [0.0, 0.4, 0.0], 600),  # top
                     plane([-0.3, 0.2, 0.3], [0.3, 0.0, 0.0], [0.0, 0.0, 0.3], 600)])  # side
    return wall, box, torch.as_tensor(EYE, dtype=torch.float32)


def test_the_view_depth_tells_in_front_behind_and_off_the_seen_surface():
    wall, _, eye = _wall_and_box()
    view = ViewDepth.build(wall, eye)
    points = torch.tensor([[-0.1, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.0, 3.0]], requires_grad=True)
    ahead, off = (x.detach() for x in view.gap(points))
    assert float(ahead[0]) > 0.05 and float(ahead[1]) < -0.05  # in front of the wall, behind it
    assert torch.isnan(ahead[2]) and float(off[2]) > 0.5 and float(off[0]) == 0.0  # far above: unseen
    # Its gradient pushes a point in front of the wall deeper along its ray, away from the camera.
    view.hidden_fit_cost(points[:1][None], contact=1.0).sum().backward()
    ray = (points[0] - eye).detach()
    assert float(-points.grad[0] @ ray) > 0 and float(points.grad[1].abs().sum()) == 0.0


def test_the_view_depth_of_a_cloud_with_repeated_points_is_that_of_its_distinct_points():
    # Env clouds of small or distant objects repeat points (fewer pixels than the cloud's size);
    # five repeats made every point its own 4th neighbour, and the grid's cells 1e-6 wide.
    wall, _, eye = _wall_and_box()
    distinct = wall[::10]
    repeated = ViewDepth.build(distinct.repeat(8, 1), eye)
    once = ViewDepth.build(distinct, eye)
    assert repeated.depth.shape == once.depth.shape and torch.equal(repeated.depth, once.depth)
    assert repeated.depth_tolerance == once.depth_tolerance > 0


def test_a_point_behind_the_camera_lies_off_the_seen_surface():
    # A fit's translation can carry points behind the camera, where the ray coordinates flip sign:
    # that must cost, not pay (a negative "off" made the cost unbounded below).
    wall, _, eye = _wall_and_box()
    view = ViewDepth.build(wall, eye)
    back = (eye - wall.mean(0)) / (eye - wall.mean(0)).norm()
    behind = eye + 0.5 * back + 0.3 * torch.linalg.cross(back, torch.tensor([0.0, 0.0, 1.0]))  # and aside
    ahead, off = view.gap(behind[None])
    assert torch.isnan(ahead[0]) and float(off[0]) > 0.5
    assert float(view.hidden_fit_cost(behind[None, None], contact=1.0)[0]) > 0.5


def test_the_hidden_translation_puts_the_box_back_flush_with_the_wall():
    wall, box, eye = _wall_and_box()
    direction, amount, _ = fit_hidden_translation(HiddenView.build(box, wall, eye))
    assert float(direction[0]) < -0.8  # out of the wall, towards the camera side
    moved_front_x = -0.3 - amount * float(direction[0])
    # Back flush, neither proud nor buried, within the depth tolerance: the spacing of the wall's
    # points (~3 cm here), which the fit spends to shorten the motion.
    assert moved_front_x == pytest.approx(0.0, abs=0.06)


def _flap_turned_out(angle=math.radians(60), seed=0):
    """The wall of `_wall_and_box` with a 0.4 x 0.3 m flap of it hinged at its bottom edge (z = 0.3,
    along y) and turned out towards the camera by `angle`: (wall, flap's points, eye, true JointFit)."""
    wall, _, eye = _wall_and_box(seed)
    g = torch.Generator().manual_seed(seed + 1)
    a, b = torch.rand(2, 600, 1, generator=g)
    flap0 = torch.tensor([0.0, -0.2, 0.3]) + a * torch.tensor([0.0, 0.4, 0.0]) + b * torch.tensor([0.0, 0.0, 0.3])
    truth = JointFit("revolute", torch.tensor([0.0, -1.0, 0.0]), torch.tensor([0.0, 0.0, 0.3]), angle, 0.0, True)
    flap1 = truth.move(flap0)
    assert float(flap1[:, 0].min()) < -0.2  # out of the wall, towards the camera (at x < 0)
    return wall, flap1, eye, truth


def test_a_turned_flap_hides_better_turned_back_than_slid_back():
    # The evidence that lets a backward revolute fit stand (`VIEW_EVIDENCE`): no slide puts a tilted
    # flap back flush with the wall it came from, and its own turn does.
    wall, flap1, eye, truth = _flap_turned_out()
    hidden = HiddenView.build(flap1, wall, eye)
    _, _, slide_cost = fit_hidden_translation(hidden)
    turn_cost = hidden_rotation_cost(hidden, truth)
    assert slide_cost - turn_cost > VIEW_EVIDENCE * hidden.tolerance_m
    # 1.2-1.8 mm against 14: where the turn's descent ends depends on the depth map's cell edges
    # (a 1e-5 change of the cell, exact k-d tree spacings against float32 `cdist`, moved it so).
    assert turn_cost < 0.2 * slide_cost


def test_a_slid_box_hides_as_well_slid_back_as_any_turn_can_beat_by_the_evidence_margin():
    # The other side: the slide puts a pulled-out box back flush (cost ~0), so no revolute fit, however
    # good its Chamfer, is let stand (drawers beat the Chamfer margin by turning 90 degrees inwards).
    wall, box, eye = _wall_and_box()
    hidden = HiddenView.build(box, wall, eye)
    _, _, slide_cost = fit_hidden_translation(hidden)
    assert slide_cost < VIEW_EVIDENCE * hidden.tolerance_m
    # And a 90-degree turn into the wall about the box's back edge hides it no better than that.
    turn = JointFit("revolute", torch.tensor([0.0, 0.0, -1.0]), torch.tensor([0.0, 0.2, 0.3]), math.pi / 2, 0.0, True)
    assert slide_cost - hidden_rotation_cost(hidden, turn) <= VIEW_EVIDENCE * hidden.tolerance_m


def _flap_on_the_wall(side: float, points: int):
    """A square flap `side` m wide hinged at its bottom edge (z = 0.3, along y) on the wall of
    `_wall_and_box` (2000 points, 2-3 cm apart), turned 40 degrees out; only its final placement
    was segmented (a backward fit): (wall, the flap's final points, eye)."""
    wall, _, eye = _wall_and_box()
    a, b = torch.rand(2, points, 1, generator=torch.Generator().manual_seed(1))
    flap0 = torch.tensor([0.0, -side / 2, 0.3]) + a * torch.tensor([0.0, side, 0.0]) + b * torch.tensor([0.0, 0.0, side])
    truth = JointFit("revolute", torch.tensor([0.0, -1.0, 0.0]), torch.tensor([0.0, 0.0, 0.3]), math.radians(40), 0.0, True)
    return wall, truth.move(flap0), eye


def test_a_part_the_view_does_not_resolve_keeps_the_turn_its_chamfer_chose(monkeypatch):
    # A 7 cm flap on a wall sampled 2-3 cm apart spans under one of the view's tolerances: turned or
    # slid back it hides as well (`VIEW_EVIDENCE` finds nothing), so the backward Chamfer, which the
    # turn wins by its margin, decides. A 30 cm flap is resolved and shows the evidence itself.
    wall, tiny, eye = _flap_on_the_wall(0.07, 12)
    hidden = HiddenView.build(tiny, wall, eye)
    assert not hidden.resolves and hidden.scale < joint_fit.VIEW_RESOLVED_RADII * hidden.tolerance_m
    best, fits = fit_joint(torch.zeros(0, 3), tiny, wall, eye=eye)
    assert fits["prismatic"].backward
    assert fits["revolute"].decision_cost < joint_fit.BACKWARD_REVOLUTE_MARGIN * fits["prismatic"].decision_cost
    assert best.kind == "revolute"
    monkeypatch.setattr(joint_fit, "VIEW_RESOLVED_RADII", 0.0)  # the view asked for evidence anyway:
    assert fit_joint(torch.zeros(0, 3), tiny, wall, eye=eye)[0].kind == "prismatic"  # none, so the slide
    monkeypatch.undo()
    wall, large, eye = _flap_on_the_wall(0.3, 180)
    assert HiddenView.build(large, wall, eye).resolves
    assert fit_joint(torch.zeros(0, 3), large, wall, eye=eye)[0].kind == "revolute"


def test_the_final_part_slid_back_onto_where_it_was_floats_in_the_initial_views_empty_space():
    # The forward fit's view cost (`JointFit.view_cost`): the flap, turned back by its true joint,
    # lies flush in the wall the initial view saw; slid back so that its centre is where the flap's
    # was, its tilted half stands out in front of that wall, where the view saw empty space.
    wall, flap1, eye, truth = _flap_turned_out()
    hidden = HiddenView.build(flap1, wall, eye)
    centre0 = truth.move(flap1, -truth.amount).mean(0)
    shift = flap1.mean(0) - centre0
    slide = JointFit("prismatic", shift / shift.norm(), None, float(shift.norm()), 0.0, False)
    turn_cost = hidden.moved_violation_m(truth, -truth.amount)
    slide_cost = hidden.moved_violation_m(slide, -slide.amount)
    # The flap's top stands 13 cm proud of the wall; the cost counts what lies beyond the view's depth
    # tolerance (its point spacing, 3.5 cm here), averaged over all the flap's points.
    assert slide_cost > 0.005 and turn_cost < 0.05 * slide_cost


def test_the_initial_part_slid_onto_the_turned_flap_floats_in_the_final_views_empty_space():
    # The view cost ahead: the flap's initial points, turned by the true joint, land on the turned
    # flap the final view saw; slid so that their centre is the turned flap's, their lower half
    # stands between the camera and the tilted flap, where the final view saw empty space.
    wall, flap1, eye, truth = _flap_turned_out()
    flap0 = truth.move(flap1, -truth.amount)
    in_flap = (wall[:, 1].abs() < 0.2) & (wall[:, 2] > 0.3) & (wall[:, 2] < 0.6)
    final_view = torch.cat([wall[~in_flap], flap1])  # the wall with the flap's opening, and the flap
    ahead = HiddenView.build(flap0, final_view, eye)
    shift = flap1.mean(0) - flap0.mean(0)
    slide = JointFit("prismatic", shift / shift.norm(), None, float(shift.norm()), 0.0, False)
    turn_cost, slide_cost = ahead.moved_violation_m(truth, truth.amount), ahead.moved_violation_m(slide, slide.amount)
    assert slide_cost > 0.005 and turn_cost < 0.05 * slide_cost, (turn_cost, slide_cost)


def test_with_the_camera_the_forward_door_fit_adds_the_view_cost_that_the_slide_pays():
    c0, c1, _, _ = _scene("door")
    eye = torch.as_tensor(EYE, dtype=torch.float32)
    seg = segment_moving(c0, c1, eye)
    best, fits = fit_joint(c0[seg.initial_mask], c1[seg.final_mask], c0, eye=eye)
    revolute, prismatic = fits["revolute"], fits["prismatic"]
    assert best is revolute and not best.backward
    assert revolute.decision_cost == revolute.cost + revolute.view_cost
    # Turned back, the door's final points lie behind or on the closed door the camera saw (a few
    # points at its edge stray); slid back, they stand in the room in front of the cabinet.
    assert revolute.view_cost < 0.2 * revolute.cost < prismatic.view_cost / 10
    # With the final cloud, the view ahead adds the door's initial points moved forward: turned they
    # land on the swung door (under a mm), slid they float in front of it (+4 cm).
    _, ahead = fit_joint(c0[seg.initial_mask], c1[seg.final_mask], c0, eye=eye, cloud1=c1)
    assert ahead["revolute"].view_cost - revolute.view_cost < 0.1 * revolute.cost
    assert ahead["prismatic"].view_cost - prismatic.view_cost > 1.0 * revolute.cost


def test_joint_fit_moves_are_invertible_and_reject_an_empty_final_part():
    fit = JointFit("revolute", torch.tensor([0.0, 0.0, 1.0]), torch.tensor([0.1, 0.2, 0.0]), 1.2, 0.0, False)
    x = torch.randn(20, 3, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(fit.move(fit.move(x), -fit.amount), x, atol=1e-5)
    with pytest.raises(ValueError, match="final points"):
        fit_joint(x, x[:0], x)


def test_trimmed_chamfer_gradient_matches_finite_differences():
    g = torch.Generator().manual_seed(1)
    a = torch.randn(2, 30, 3, generator=g, dtype=torch.float64, requires_grad=True)
    b = torch.randn(40, 3, generator=g, dtype=torch.float64)
    # The nearest neighbours and the trimmed set are locally constant, so the loss is smooth there.
    assert torch.autograd.gradcheck(lambda x: trimmed_chamfer(x, b, 0.3), (a,), eps=1e-7, atol=1e-5)
    loss = trimmed_chamfer(a, b, 0.3).sum()
    loss.backward()
    assert a.grad.abs().sum() > 0


def test_trimmed_chamfer_is_the_trimmed_mean_of_exact_nearest_distances():
    g = torch.Generator().manual_seed(2)
    a = torch.randn(3, 50, 3, generator=g, dtype=torch.float64)
    b = torch.randn(70, 3, generator=g, dtype=torch.float64)
    d = ((a[:, :, None] - b[None, None]) ** 2).sum(-1).sqrt().min(-1).values  # (3, 50) brute force
    expected = d.sort(-1).values[:, :35].mean(-1)  # the best 70% of 50 points
    torch.testing.assert_close(trimmed_chamfer(a, b, 0.3), expected)


def _toy_starts():
    """Three starts (H = 3) on a 2-D landscape with several minima, and the per-start loss (H,)."""
    starts = torch.tensor([[0.0, 0.0], [2.0, 1.0], [-3.0, -1.0]])
    return starts, lambda p: (p[0] - torch.tensor([1.0, -2.0])).pow(2).sum(-1) + torch.sin(3 * p[0]).sum(-1)


def test_descend_starts_is_torch_adam_and_a_kept_start_follows_its_own_path():
    from agents.aotnet.joint_fit import descend_starts

    starts, loss = _toy_starts()
    x = starts.clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=0.1)
    for _ in range(25):
        opt.zero_grad()
        loss([x]).sum().backward()
        opt.step()
    [alone] = descend_starts([starts], loss, loss, steps=25, lr=0.1, prune_after=10**9)
    torch.testing.assert_close(alone, x.detach(), atol=0, rtol=0)
    # Pruned to the 2 best (lowest loss) after 5 steps: the dropped start is the one ranked worst
    # then, and the kept ones end exactly where they end without pruning.
    [pruned] = descend_starts([starts], loss, loss, steps=25, lr=0.1, prune_after=5, keep=2)
    [at5] = descend_starts([starts], loss, loss, steps=5, lr=0.1, prune_after=10**9)
    kept = loss([at5]).topk(2, largest=False).indices
    torch.testing.assert_close(pruned, alone[kept], atol=0, rtol=0)
    assert pruned.shape == (2, 2)


def test_descend_starts_leaves_a_parameter_the_loss_ignores():
    from agents.aotnet.joint_fit import descend_starts

    starts, loss = _toy_starts()
    ignored = torch.randn(3, 3)
    moved, same = descend_starts([starts, ignored], loss, loss, steps=5, lr=0.1)
    torch.testing.assert_close(same, ignored, atol=0, rtol=0)
    assert (moved - starts).abs().min() > 0


def test_segmentation_neighbours_and_surface_gap_match_brute_force():
    # The k-d tree searches give the exact distance-matrix answers (float64 distances, unlike
    # float32 `cdist`, whose matrix-product form is ~1e-3 m off at these distances).
    from agents.aotnet.segment import nearest_distance, self_knn, surface_gap, view_coordinates

    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(600, 3, generator=g), torch.rand(500, 3, generator=g) + 0.1
    exact = lambda x, y: torch.cdist(x.double(), y.double(), compute_mode="donot_use_mm_for_euclid_dist").float()
    dist, index = self_knn(a, 6)
    torch.testing.assert_close(dist, exact(a, a).topk(6, largest=False).values, atol=1e-6, rtol=0)
    assert (index[:, 0] == torch.arange(600)).all()  # itself first
    torch.testing.assert_close(nearest_distance(a, b), exact(a, b).min(1).values, atol=1e-6, rtol=0)
    torch.testing.assert_close(nearest_distance(b, a), exact(a, b).min(0).values, atol=1e-6, rtol=0)

    eye = torch.tensor([0.5, -2.0, 0.5])
    forward = torch.cat([a, b]).mean(0) - eye
    forward = forward / forward.norm()
    ray_a, depth_a = view_coordinates(a, eye, forward)
    ray_b, depth_b = view_coordinates(b, eye, forward)
    spacing = exact(ray_b, ray_b).topk(5, largest=False).values[:, -1].median()
    near = exact(ray_a, ray_b) < 2.0 * spacing
    surface = torch.where(near, depth_b[None], torch.tensor(float("inf"))).min(-1).values
    got = surface_gap(a, b, eye)
    torch.testing.assert_close(got, surface - depth_a, atol=1e-5, rtol=0)
    assert (got > 0.02).any() and (got < -0.02).any() and torch.isinf(got).any()  # all three cases occur


TRAY_EYE = np.array([-1.0, 0.3, 1.5])  # high in front: the camera looks into the tray


def _tray(rng, out):
    """A low drawer (a 45 cm deep tray with 5-6 cm walls) at z = 0.3, pulled out by `out` m along -x."""
    x, y, z = np.eye(3)
    pts = np.concatenate([_plane(rng, np.array([-0.02, -0.3, 0.3]), 0.6 * y, 0.06 * z, 1000),  # front
                          _plane(rng, np.array([0.0, -0.28, 0.32]), 0.45 * x, 0.56 * y, 3000),  # bottom
                          _plane(rng, np.array([0.0, -0.28, 0.32]), 0.45 * x, 0.05 * z, 400),  # sides
                          _plane(rng, np.array([0.0, 0.28, 0.32]), 0.45 * x, 0.05 * z, 400),
                          _plane(rng, np.array([0.45, -0.28, 0.32]), 0.56 * y, 0.05 * z, 400)])  # back
    return pts - out * x


def _tray_body(rng):
    """Its stand: the front below the tray, a side wall and a back wall."""
    x, y, z = np.eye(3)
    return np.concatenate([_plane(rng, np.array([-0.02, -0.3, 0.0]), 0.6 * y, 0.3 * z, 3000),
                           _plane(rng, np.array([0.0, -0.32, 0.0]), 0.5 * x, 0.45 * z, 2000),
                           _plane(rng, np.array([0.5, -0.32, 0.0]), 0.64 * y, 0.6 * z, 3000)])


@pytest.mark.parametrize("seed", [0, 1])
def test_landing_takes_a_forward_slide_back_from_the_drawers_depth_to_its_travel(seed):
    # Seen from above, the tray's bottom slides along itself and its front lies too near the
    # pulled-out bottom to count as changed: segmentation keeps the back of the initial tray and
    # the front of the final one, about the tray's depth (45 cm) apart, and the Chamfer slide
    # follows them. Its final points, moved back, land on the initial cloud only at the true 30 cm.
    rng = np.random.default_rng(seed)
    body = _tray_body(rng)
    c0, _ = _render([body, _tray(rng, 0.0)], rng, eye=TRAY_EYE)
    c1, _ = _render([body, _tray(rng, 0.3)], rng, eye=TRAY_EYE)
    eye = torch.as_tensor(TRAY_EYE, dtype=torch.float32)
    seg = segment_moving(c0, c1, eye)
    part1 = c1[seg.final_mask]
    best, _ = fit_joint(c0[seg.initial_mask], part1, c0, eye=eye)
    assert best.kind == "prismatic" and not best.backward
    assert float(best.axis @ torch.tensor([-1.0, 0.0, 0.0])) > 0.99
    assert best.amount > 0.45  # the bias this test is about
    assert land_motion(best, part1, c0, seg.spacing_initial).amount == pytest.approx(0.3, abs=0.015)


def test_landing_puts_a_backward_slide_that_stopped_short_back_where_the_front_was():
    # A drawer's depth from the view's depth map is only as fine as the cloud's spacing; its final
    # front, moved back, must land on the initial front (where the cabinet's front still is).
    c0, c1, _, _ = _scene("drawer")
    eye = torch.as_tensor(EYE, dtype=torch.float32)
    seg = segment_moving(c0, c1, eye)
    part1 = c1[seg.final_mask]
    best, _ = fit_joint(c0[seg.initial_mask], part1, c0, eye=eye)
    true = replace(best, axis=torch.tensor([-1.0, 0.0, 0.0]), amount=0.3)
    for start in (0.25, 0.3, 0.35):  # 17% short, exact, 17% long
        landed = land_motion(replace(true, amount=start), part1, c0, seg.spacing_initial)
        assert landed.amount == pytest.approx(0.3, abs=0.01), start
    # Where no amount lands more points than the fitted one (nothing seen to land on), it stays.
    elsewhere = c0 + torch.tensor([0.0, 5.0, 0.0])
    assert land_motion(replace(true, amount=0.25), part1, elsewhere, seg.spacing_initial).amount == 0.25
