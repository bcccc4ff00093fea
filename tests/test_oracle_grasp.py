"""Grasp grounding (`agents.oracle.ground_grasp`) and the controller's travel bookkeeping, on
synthetic point sets with answers worked out by hand. CPU-only, no simulator."""

import numpy as np
import pytest

from agents.controller import MAX_SAG_LEAD_RAD, ControllerConfig, InteractionController, KinematicModel, rotation_about
from agents.oracle import (COLLISION_TOLERANCE, DISTINCT_GRASP_M, FACE_SNAP_COS, TURNED_CLOSINGS, IndexedPoints,
                           _face_normal, _grasp_pose,
                           _grip_continues_past_fingers, fingertip_collisions,
                           _hooks, _pieces, _turned_about_approach, gripper_collisions,
                           ground_grasp, ground_grasps, path_collisions, pivots_in_pinch)


def box_surface(lo, hi, step=0.005) -> np.ndarray:
    """Points on the faces of an axis-aligned box, about `step` apart: (M, 3)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        ua = np.arange(lo[a], hi[a] + 1e-9, step)
        ub = np.arange(lo[b], hi[b] + 1e-9, step)
        grid = np.stack(np.meshgrid(ua, ub, indexing="ij"), -1).reshape(-1, 2)
        for value in (lo[axis], hi[axis]):
            p = np.zeros((len(grid), 3))
            p[:, a], p[:, b], p[:, axis] = grid[:, 0], grid[:, 1], value
            out.append(p)
    return np.concatenate(out)


def door_with_bar():
    """A 0.5 x 1.0 m door facing -x, hinged about +z at y = 0 (it opens towards -x), with a
    vertical bar handle 4 cm proud of its face near the free edge (y = 0.45)."""
    panel = box_surface((-0.02, 0.0, 0.5), (0.0, 0.5, 1.5), step=0.01)
    bar = box_surface((-0.06, 0.44, 0.9), (-0.04, 0.46, 1.1), step=0.004)
    feet = np.concatenate([box_surface((-0.04, 0.445, z - 0.005), (-0.02, 0.455, z + 0.005), 0.003) for z in (0.92, 1.08)])
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), 1.5)
    return panel, bar, feet, kin


def test_gripper_collisions_counts_swept_points_and_the_ground():
    grasp = np.eye(4)
    grasp[:3, :3] = np.stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], axis=1)  # z = +x approach, y = +z closing
    grasp[:3, 3] = (0.0, 0.0, 0.5)
    assert gripper_collisions(grasp, np.zeros((0, 3)), sweep=0.1) == 0
    # On the +y finger's path (2 cm behind the TCP, 5 cm up the closing axis, world +z): one hit.
    assert gripper_collisions(grasp, np.array([[-0.02, 0.0, 0.55]]), sweep=0.1) == 1
    # Between the open fingers, where the grasped part goes: free.
    assert gripper_collisions(grasp, np.array([[0.0, 0.0, 0.5]]), sweep=0.1) == 0
    # Closing vertically 5 cm above the ground: the hand (10 cm along y) would go through it.
    low = grasp.copy()
    low[2, 3] = 0.05
    points = np.array([[5.0, 5.0, 5.0]])
    assert gripper_collisions(low, points, sweep=0.1) == len(points) + 1


def test_indexed_points_give_the_same_collision_counts_as_the_bare_array():
    # The k-d tree only skips points no gripper box can reach: over random poses around a dense
    # cloud, open and closed, swept and not, every count matches the brute-force one.
    rng = np.random.default_rng(0)
    points = rng.uniform((-0.3, -0.3, 0.2), (0.3, 0.3, 0.8), size=(20000, 3))
    indexed = IndexedPoints(points)
    counts = []
    for _ in range(40):
        grasp = np.eye(4)
        grasp[:3, :3] = rotation_about(rng.normal(size=3), rng.uniform(0, np.pi))
        grasp[:3, 3] = rng.uniform((-0.2, -0.2, 0.4), (0.2, 0.2, 0.6))
        for sweep, closed in ((0.1, False), (0.0, True)):
            bare = gripper_collisions(grasp, points, sweep, closed)
            assert gripper_collisions(grasp, indexed, sweep, closed) == bare
            counts.append(bare)
        assert fingertip_collisions(grasp, indexed) == fingertip_collisions(grasp, points)
    assert max(counts) > 100 and len(set(counts)) > 10  # the poses do hit the points, variously


def test_closed_fingers_are_mirror_images_that_meet_at_the_tcp():
    # A point 1 cm to either side of the TCP, along the closing axis, lies inside a closed finger
    # and outside the open ones; one 5 cm out (where the open fingers are) is free once they close.
    grasp = np.eye(4)
    grasp[2, 3] = 0.5  # approach down +z, well above the ground
    for side in (1.0, -1.0):
        near, far = np.array([[0.0, side * 0.01, 0.49]]), np.array([[0.0, side * 0.05, 0.49]])
        assert gripper_collisions(grasp, near, sweep=0.0, closed=True) == 1
        assert gripper_collisions(grasp, near, sweep=0.0) == 0
        assert gripper_collisions(grasp, far, sweep=0.0, closed=True) == 0
        assert gripper_collisions(grasp, far, sweep=0.0) == 1


def test_door_bar_is_pinched_across_from_the_front():
    panel, bar, feet, kin = door_with_bar()
    part = np.concatenate([panel, bar, feet])
    g = ground_grasp(part, kin, front=np.array([-1.0, 0.0, 0.0]))
    assert g.kind == "handle" and g.mode == "grasp"
    np.testing.assert_allclose(g.grasp[:3, 2], [1.0, 0.0, 0.0], atol=0.05)  # approach into the face
    assert abs(g.grasp[:3, 1] @ [0.0, 0.0, 1.0]) < 0.1  # closing across the vertical bar
    assert np.linalg.norm(g.grasp[1:3, 3] - [0.45, 1.0]) < 0.03
    assert -0.06 < g.grasp[0, 3] < -0.04  # the TCP within the bar's thickness


def test_a_pinch_closing_along_a_bar_is_seen_even_on_a_sparse_cloud():
    # A horizontal bar (along y), 2 cm thick and tall, sampled every 1.5 cm as a far object would be.
    bar = box_surface((-0.06, 0.3, 0.99), (-0.04, 0.5, 1.01), step=0.015)
    center, outward = np.array([-0.06, 0.4, 1.0]), np.array([-1.0, 0.0, 0.0])
    top, depth = 0.06, 0.01
    y, z = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    # Closing along the bar: the open fingers would come down on it; across it (vertically): free.
    assert _grip_continues_past_fingers(bar, center, outward, y, np.cross(outward, y), top, depth)
    assert not _grip_continues_past_fingers(bar, center, outward, z, np.cross(outward, z), top, depth)
    # Nor does the door face behind the bar count: it lies below the fingertips.
    face = box_surface((-0.02, 0.2, 0.9), (0.0, 0.6, 1.1), step=0.015)
    assert not _grip_continues_past_fingers(np.concatenate([bar, face]), center, outward, z, np.cross(outward, z), top, depth)


def test_a_knob_seen_as_one_point_is_pinched_and_depth_noise_is_not():
    # The door's face seen at 2048 points: 2 cm spacing. A knob 4.5 cm proud got one point.
    panel, _, _, kin = door_with_bar()
    face = panel[panel[:, 0] < -0.019][::4]
    knob = np.array([[-0.065, 0.42, 1.0]])
    g = ground_grasp(np.concatenate([face, knob]), kin, front=np.array([-1.0, 0.0, 0.0]))
    assert g.kind == "handle"
    np.testing.assert_allclose(g.grasp[:3, 2], [1.0, 0.0, 0.0], atol=1e-3)  # approach into the face
    np.testing.assert_allclose(np.abs(g.grasp[:3, 1]), [0.0, 1.0, 0.0], atol=1e-3)  # closing across the axis
    np.testing.assert_allclose(g.grasp[:3, 3], knob[0] + [0.021, 0.0, 0.0], atol=1e-3)  # fingers wrap its end
    # One point 5 mm proud is depth noise: no knob there.
    noisy = np.array([[-0.025, 0.42, 1.0]])
    g = ground_grasp(np.concatenate([face, noisy]), kin, front=np.array([-1.0, 0.0, 0.0]))
    assert np.linalg.norm(g.grasp[:3, 3] - noisy[0]) > 0.02


def test_labelled_handle_points_win_over_geometry():
    panel, bar, feet, kin = door_with_bar()
    part = np.concatenate([panel, bar, feet])
    knob = box_surface((-0.05, 0.30, 0.70), (-0.02, 0.33, 0.73), step=0.003)
    g = ground_grasp(np.concatenate([part, knob]), kin, front=np.array([-1.0, 0.0, 0.0]), handle_points=knob)
    assert np.linalg.norm(g.grasp[1:3, 3] - [0.315, 0.715]) < 0.02


def test_a_lever_is_pinched_near_its_far_end_from_above():
    # A faucet lever: a 10 cm arm along +y from a vertical axis, 5 cm above the ground.
    arm = box_surface((-0.01, 0.0, 0.05), (0.01, 0.10, 0.065), step=0.003)
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]), 1.5)
    g = ground_grasp(arm, kin, front=np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(g.grasp[:3, 2], [0.0, 0.0, -1.0], atol=0.05)  # from above: the hand clears the ground
    assert 0.06 < g.grasp[1, 3] < 0.09  # towards the far end, short of it


def test_pieces_splits_separate_blobs():
    a = box_surface((0, 0, 0), (0.02, 0.02, 0.02), step=0.004)
    b = box_surface((0.1, 0, 0), (0.12, 0.02, 0.02), step=0.004)
    pieces = _pieces(np.concatenate([a, b]))
    assert sorted(len(p) for p in pieces) == sorted([len(a), len(b)])


SPARSE_STEP = 0.012
"""A camera cloud's sampling of a door, in m."""


def sparse_door_face():
    """The front face (x = -0.02) of a 0.5 x 1.0 m door facing -x, sampled as a camera sees it
    (`SPARSE_STEP` apart), and its hinge about +z at y = 0."""
    face = box_surface((-0.02, 0.0, 0.5), (0.0, 0.5, 1.5), step=SPARSE_STEP)
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), 1.5)
    return face[face[:, 0] < -0.019], kin


def test_a_handle_beside_a_rim_is_found_on_a_sparse_cloud(monkeypatch):
    # A camera cloud of a door facing -x (`sparse_door_face`): a bar handle 2 cm proud near the free
    # edge and, 20 cm above it, a strip along that edge just as proud. Both are the face's top: too
    # wide to pinch as one, so the top is split into pieces, which on this sampling connect only
    # within its spacing.
    face, kin = sparse_door_face()
    bar = box_surface((-0.04, 0.40, 0.90), (-0.02, 0.44, 1.10), step=SPARSE_STEP)
    rim = box_surface((-0.04, 0.30, 1.30), (-0.02, 0.50, 1.32), step=SPARSE_STEP)
    part = np.concatenate([face, bar, rim])

    def bar_pinches():
        return [g for g in ground_grasps(part, kin, front=np.array([-1.0, 0.0, 0.0]))
                if g.kind == "handle" and np.linalg.norm(g.grasp[1:3, 3] - [0.42, 1.0]) < 0.1
                and g.grasp[:3, 2] @ [1.0, 0.0, 0.0] > 0.9]

    assert bar_pinches()  # approached from the front, on the bar
    monkeypatch.setattr("agents.oracle.PIECE_GAP_SPACINGS", 0.0)  # the fixed 8 mm gap: every piece a point
    assert not bar_pinches()


def test_a_vertical_bar_seen_as_a_few_points_is_pinched_across_not_along():
    # A camera cloud of a door facing -x at the env's density (3 cm apart), with a vertical bar
    # handle 4 cm proud that got three points 3.5 cm apart, one above the other, and hides the face
    # behind it (table door proc_Door_100002 and fridge proc_Refrigerator_100000 show such bars).
    # A pinch across the bar (closing along y) has one bar point between its pads; a pinch along it
    # (closing along z) has two, but holds nothing. Between the bar's points a window sees only
    # the face: that is no pinch of the bar.
    from agents.oracle import _pinches

    face = box_surface((-0.02, 0.0, 0.5), (0.0, 0.5, 1.5), step=0.03)
    face = face[face[:, 0] < -0.019]
    behind_bar = (np.abs(face[:, 1] - 0.45) < 0.035) & (face[:, 2] > 0.95) & (face[:, 2] < 1.06)
    face = face[~behind_bar]
    bar = np.array([[-0.06, 0.45, 0.97], [-0.06, 0.451, 1.005], [-0.06, 0.449, 1.04]])
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), 1.5)
    part, outward = np.concatenate([face, bar]), np.array([-1.0, 0.0, 0.0])
    g = ground_grasp(part, kin, front=outward)
    assert g.kind == "handle"
    assert abs(g.grasp[:3, 1] @ [0.0, 0.0, 1.0]) < 0.1  # closing across the bar
    assert np.linalg.norm(bar[:, 1:] - g.grasp[1:3, 3], axis=1).min() < 0.005  # centred on a bar point
    pinches = [pose for pose, _ in _pinches(bar, outward, kin, part)]
    assert pinches
    for pose in pinches:  # every pinch's fingers wrap the bar, none closes on the face behind it
        assert pose[0, 3] < -0.05


def test_a_bar_beside_a_face_nearly_as_proud_is_pinched_from_a_shallower_top(monkeypatch):
    # A door facing -x with a vertical bar 4 cm proud (on a gap) whose top end touches a ring 8 mm
    # less proud (a washing-machine door's face around its handle). Within the 12 mm band the top is
    # bar and ring in one piece, too wide to pinch; within half of it, the bar alone.
    from agents.oracle import _pinches

    face, kin = sparse_door_face()
    bar = box_surface((-0.06, 0.41, 0.85), (-0.04, 0.43, 1.10), step=SPARSE_STEP)
    ring = box_surface((-0.052, 0.20, 1.10), (-0.02, 0.43, 1.13), step=SPARSE_STEP)
    part, outward = np.concatenate([face, bar, ring]), np.array([-1.0, 0.0, 0.0])
    pinches = [g for g, _ in _pinches(part, outward, kin)]
    assert pinches
    for g in pinches:  # on the bar, approached from the front, fingers 6 mm under its front
        assert abs(g[1, 3] - 0.42) < 0.01 and 0.85 <= g[2, 3] <= 1.10 and g[:3, 2] @ -outward > 0.99
        assert g[0, 3] == pytest.approx(-0.054, abs=1e-6)
    monkeypatch.setattr("agents.oracle.PROTRUSION_MIN_DEPTH_M", 1.0)  # no shallower band
    assert not _pinches(part, outward, kin)


def test_a_round_grip_approached_along_its_axis_is_also_offered_turned():
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.5)
    outward = np.array([0.0, 0.0, 1.0])
    knob = box_surface((-0.02, -0.02, 0.1), (0.02, 0.02, 0.1), step=0.004)
    pinch = _grasp_pose(-outward, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.09]))
    turned = _turned_about_approach([(pinch, knob)], outward, kin)
    assert len(turned) == TURNED_CLOSINGS - 1
    closings = [g[:3, 1] for g, _ in turned]
    angles = sorted(np.degrees(np.arctan2(c[1], c[0])) % 180 for c in closings)
    np.testing.assert_allclose(angles, [30, 60, 90, 120, 150], atol=1e-6)
    for g, _ in turned:  # same position and approach
        np.testing.assert_allclose(g[:3, 3], pinch[:3, 3])
        np.testing.assert_allclose(g[:3, 2], pinch[:3, 2], atol=1e-9)
    lever = box_surface((0.0, -0.01, 0.1), (0.1, 0.01, 0.1), step=0.004)  # elongated: its closing is not free
    assert _turned_about_approach([(pinch, lever)], outward, kin) == []
    side = np.array([1.0, 0.0, 0.0])  # not along the axis
    assert _turned_about_approach([(pinch, knob)], side, kin) == []
    level_axis = KinematicModel("revolute", side, np.zeros(3), 1.5)  # a bucket handle's hub, from the side
    assert _turned_about_approach([(pinch, knob)], side, level_axis) == []


def test_a_hook_is_also_offered_with_a_level_hand():
    # A faucet's side lever (along +y from a vertical axis), hooked from the front (-x) with the
    # fingers closed: the first hook's hand lies across the opening direction; a level one is added.
    lever = box_surface((-0.01, 0.0, 0.08), (0.01, 0.12, 0.1), step=0.004)
    kin = KinematicModel("revolute", np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0]), np.zeros(3), 1.5)
    hooks = _hooks(lever, np.array([-1.0, 0.0, 0.0]), kin, lever)
    assert len(hooks) == 2
    first, level = hooks[0][0], hooks[1][0]
    assert abs(first[:3, 1][2]) > 0.1 and abs(level[:3, 1][2]) < 1e-9  # tilted, then level closing
    np.testing.assert_allclose(level[:3, 3], first[:3, 3])
    np.testing.assert_allclose(level[:3, 2], first[:3, 2], atol=1e-9)


def test_rotation_travel_is_the_turn_about_the_axis():
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.0)
    start = rotation_about(np.array([1.0, 0.0, 0.0]), 0.3)
    assert kin.rotation_travel(start, rotation_about(kin.axis, 0.4) @ start) == pytest.approx(0.4, abs=1e-9)
    assert kin.rotation_travel(start, rotation_about(kin.axis, -0.2) @ start) == pytest.approx(-0.2, abs=1e-9)


def _regrasping_a_door() -> InteractionController:
    """A controller about to close its first regrasp, carried 0.6 rad along a door's hinge."""
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.5)
    grasp = np.eye(4)
    grasp[:3, 3] = (0.3, 0.0, 0.5)
    c = InteractionController(grasp, kin)
    c._travel, c.regrasps = 0.6, 1
    c.grasp = kin.carry(c._grasp0, 0.6)  # where the model says the part was last held
    c._set_stage("close")
    return c


def test_regrasp_that_closes_on_nothing_returns_to_the_initial_grasp():
    c = _regrasping_a_door()
    obs = dict(tcp_pose=np.r_[c.grasp[:3, 3], 1.0, 0, 0, 0], gripper_opening=np.array([0.0]),
               finger_contact=np.array([1.0, 1.0]))
    for _ in range(c.config.close_steps):
        c.act(obs)
    assert c.stage == "pregrasp" and c.regrasps == 2
    assert c.estimated_travel == 0.0
    np.testing.assert_allclose(c.grasp, c._grasp0)


def test_ground_grasps_ranks_distinct_grasps_best_first():
    panel, bar, feet, kin = door_with_bar()
    part = np.concatenate([panel, bar, feet])
    grasps = ground_grasps(part, kin, front=np.array([-1.0, 0.0, 0.0]))
    assert len(grasps) >= 2 and grasps[-1].kind == "edge"
    np.testing.assert_array_equal(grasps[0].grasp, ground_grasp(part, kin, front=np.array([-1.0, 0.0, 0.0])).grasp)
    for i, a in enumerate(grasps):  # none repeats another: apart, or approached differently
        for b in grasps[i + 1:]:
            assert np.linalg.norm(a.grasp[:3, 3] - b.grasp[:3, 3]) >= DISTINCT_GRASP_M or a.grasp[:3, 2] @ b.grasp[:3, 2] < 0.7


def _empty_grip_obs(position) -> dict:
    return dict(tcp_pose=np.r_[position, 1.0, 0, 0, 0], gripper_opening=np.array([0.0]),
                finger_contact=np.array([0.0, 0.0]))


def _fail_in_place(c: InteractionController) -> None:
    """Close on nothing at the current grasp, then hold still until the slip logic acts."""
    c._set_stage("close")
    while c.stage == "close":
        c.act(_empty_grip_obs(c.grasp[:3, 3]))
    while c.stage == "open":
        c.act(_empty_grip_obs(c.grasp[:3, 3]))


def test_a_grasp_that_fails_twice_without_moving_the_part_hands_over_to_the_next_fallback():
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.5)
    first, second = np.eye(4), np.eye(4)
    first[:3, 3], second[:3, 3] = (0.3, 0.0, 0.5), (0.4, 0.0, 0.8)
    c = InteractionController(first, kin, fallbacks=[(second, "hook")])
    _fail_in_place(c)  # once can be chance: the same grasp again
    assert c.stage == "pregrasp" and c.regrasps == 1 and c.fallbacks_used == 0
    np.testing.assert_allclose(c.grasp[:3, 3], first[:3, 3])
    _fail_in_place(c)
    assert c.stage == "pregrasp" and c.regrasps == 2 and c.fallbacks_used == 1 and not c.fallbacks
    assert c.mode == "hook"
    np.testing.assert_allclose(c.grasp[:3, 3], second[:3, 3])


def _pulling_drawer_with_a_fallback():
    """A controller pulling a drawer (opens along -x) with its grasp and one fallback 20 cm aside."""
    kin = KinematicModel("prismatic", np.array([-1.0, 0.0, 0.0]), np.zeros(3), 0.4)
    first, second = np.eye(4), np.eye(4)
    first[:3, 3], second[:3, 3] = (0.3, 0.0, 0.5), (0.3, 0.2, 0.5)
    c = InteractionController(first, kin, fallbacks=[(second, "grasp")])
    c._set_stage("open")
    return c, first, second


def test_a_slip_after_moving_the_part_regrasps_the_same_grasp_where_it_was_held():
    c, first, _ = _pulling_drawer_with_a_fallback()
    c._held_at, c._travel_at_grasp = first[:3, 3].copy(), 0.0
    held = dict(tcp_pose=np.r_[first[:3, 3] + [-0.05, 0, 0], 1.0, 0, 0, 0], gripper_opening=np.array([0.02]),
                finger_contact=np.array([1.0, 1.0]))
    c.act(held)  # 5 cm out: past `fallback_progress_m`
    lost = _empty_grip_obs(first[:3, 3] + [-0.05, 0, 0])
    for _ in range(c.config.slip_steps):
        c.act(lost)
    assert c.stage == "pregrasp" and c.fallbacks_used == 0 and len(c.fallbacks) == 1
    np.testing.assert_allclose(c.grasp[:3, 3], first[:3, 3] + [-0.05, 0, 0])


def test_a_slip_before_moving_the_part_tries_the_fallback_carried_to_the_parts_travel():
    c, first, second = _pulling_drawer_with_a_fallback()
    c._travel = c._travel_at_grasp = 0.1  # an earlier grasp opened it 10 cm
    c._held_at = first[:3, 3] + [-0.1, 0, 0]
    c._idle_failures = 1  # and this one has already failed once without moving it
    for _ in range(c.config.slip_steps):
        c.act(_empty_grip_obs(c._held_at))
    assert c.stage == "pregrasp" and c.fallbacks_used == 1
    np.testing.assert_allclose(c.grasp[:3, 3], second[:3, 3] + [-0.1, 0, 0])


def test_fallback_grasps_are_checked():
    kin = KinematicModel("prismatic", np.array([-1.0, 0.0, 0.0]), np.zeros(3), 0.4)
    with pytest.raises(ValueError, match="mode"):
        InteractionController(np.eye(4), kin, fallbacks=[(np.eye(4), "shove")])
    with pytest.raises(ValueError, match="finite"):
        InteractionController(np.eye(4), kin, fallbacks=[(np.full((4, 4), np.nan), "grasp")])


def _controller_with_compliance(c: float, joint: str = "revolute") -> InteractionController:
    kin = KinematicModel(joint, np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.5)
    grasp = np.eye(4)
    grasp[:3, 3] = (0.3, 0.0, 0.5)
    ctrl = InteractionController(grasp, kin)
    ctrl.config.radial_compliance = c
    return ctrl


def test_a_rigid_opening_target_stays_on_the_models_path():
    ctrl = _controller_with_compliance(0.0)
    model_target = ctrl.kinematics.carry(ctrl._grasp0, 0.5)[:3, 3]
    # The TCP drifted 5 cm outwards: a rigid target keeps the model's radius.
    tcp = rotation_about(np.array([0.0, 0.0, 1.0]), 0.3) @ np.array([0.35, 0.0, 0.5])
    out = ctrl._compliant_target(tcp, model_target, 0.2)
    assert np.linalg.norm(out[:2]) == pytest.approx(0.3 / np.cos(0.1), abs=1e-9)
    assert np.arctan2(out[1], out[0]) == pytest.approx(0.5, abs=1e-9)  # the TCP's angle + the lead
    assert out[2] == pytest.approx(0.5)


def test_a_compliant_opening_target_follows_the_tcps_radius_without_cutting_inside():
    lead = 0.2
    ctrl = _controller_with_compliance(1.0)
    tcp = np.array([0.35, 0.0, 0.52])
    out = ctrl._compliant_target(tcp, ctrl.kinematics.carry(ctrl._grasp0, lead)[:3, 3], lead)
    # The straight move from the TCP to the target cuts inside the TCP's circle half as deep as a
    # move to the point on it would (r (1 - cos(lead / 2)) at the chord's middle).
    cut = 0.35 - np.linalg.norm(((tcp + out) / 2)[:2])
    assert 0 < cut < 0.55 * 0.35 * (1 - np.cos(lead / 2))
    assert np.linalg.norm(out[:2]) == pytest.approx(0.35 / np.cos(lead / 2), abs=1e-9)
    assert np.arctan2(out[1], out[0]) == pytest.approx(lead, abs=1e-9)
    assert out[2] == pytest.approx(0.52)  # the TCP's height along the axis is kept
    half = _controller_with_compliance(0.5)._compliant_target(tcp, ctrl.kinematics.carry(ctrl._grasp0, lead)[:3, 3], lead)
    assert np.linalg.norm(half[:2]) == pytest.approx(0.325 / np.cos(lead / 2), abs=1e-9)
    # Near the axis the lead is a large angle; the outward correction is capped there.
    wide = ctrl._compliant_target(tcp, ctrl.kinematics.carry(ctrl._grasp0, 1.6)[:3, 3], 1.6)
    assert np.linalg.norm(wide[:2]) == pytest.approx(0.35 / np.cos(MAX_SAG_LEAD_RAD / 2), abs=1e-9)


def test_a_compliant_prismatic_target_moves_part_way_to_the_tcps_line():
    ctrl = _controller_with_compliance(0.5, "prismatic")
    model_target = np.array([0.3, 0.0, 0.6])
    out = ctrl._compliant_target(np.array([0.32, 0.0, 0.5]), model_target, 0.08)
    np.testing.assert_allclose(out, [0.31, 0.0, 0.59], atol=1e-12)


def test_an_empty_hand_sweeping_near_the_axis_does_not_finish_the_opening():
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.5)
    grasp = np.eye(4)
    grasp[:3, 3] = (0.06, 0.0, 0.5)  # 6 cm from the hinge
    c = InteractionController(grasp, kin)
    c._set_stage("open")
    c._held_at, c._held_rot = grasp[:3, 3].copy(), np.eye(3)
    swept = rotation_about(kin.axis, 1.7) @ grasp[:3, 3]  # past goal_fraction * travel
    empty = _empty_grip_obs(swept)
    c.act(empty)
    assert c.estimated_travel > c.config.goal_fraction * kin.travel and c.stage == "open"
    held = dict(empty, gripper_opening=np.array([0.02]), finger_contact=np.array([1.0, 1.0]))
    c.act(held)
    assert c.stage == "done"


def test_an_empty_regrasp_off_where_the_hand_last_held_tries_there_once_then_the_start():
    c = _regrasping_a_door()
    held = c.grasp[:3, 3] + [0.0, 0.05, 0.0]  # where the hand last held it: 5 cm away
    c._last_held_position = held.copy()
    for _ in range(c.config.close_steps):
        c.act(_empty_grip_obs(c.grasp[:3, 3]))
    assert c.stage == "pregrasp" and c.regrasps == 2 and c.estimated_travel == 0.6
    np.testing.assert_allclose(c.grasp[:3, 3], held)
    c._set_stage("close")
    for _ in range(c.config.close_steps):
        c.act(_empty_grip_obs(c.grasp[:3, 3]))
    assert c.stage == "pregrasp" and c.regrasps == 3 and c.estimated_travel == 0.0
    np.testing.assert_allclose(c.grasp, c._grasp0)


def test_a_held_part_that_does_not_follow_counts_as_a_slip():
    c, first, _ = _pulling_drawer_with_a_fallback()
    c._held_at = first[:3, 3].copy()
    stuck = dict(tcp_pose=np.r_[first[:3, 3], 1.0, 0, 0, 0], gripper_opening=np.array([0.05]),
                 finger_contact=np.array([1.0, 0.0]))  # fingers on something that does not move
    for _ in range(c.config.stall_steps):
        c.act(stuck)
        assert c.stage == "open"
    c.act(stuck)
    assert c.stage == "pregrasp" and c.regrasps == 1
    # A part that follows the hand, 1 cm a step, is never taken for stalled.
    c, first, _ = _pulling_drawer_with_a_fallback()
    c._held_at = first[:3, 3].copy()
    for i in range(3 * c.config.stall_steps):
        c.act(dict(stuck, tcp_pose=np.r_[first[:3, 3] + [-0.01 * i, 0, 0], 1.0, 0, 0, 0]))
        if c.stage != "open":
            break
    assert c.stage in ("open", "done") and c.regrasps == 0


def test_a_toggle_lever_too_small_to_pinch_with_leverage_is_pushed_at_its_end():
    # An 18 x 8 x 13 mm lever on a switch plate, turning about +y through a point 2 mm inside
    # the plate: every pinch of it lies within a finger pad of the axis and would turn inside the
    # fingers, so closed fingers push its front-most end along the opening direction.
    lever = box_surface((-0.015, -0.004, 0.063), (0.003, 0.004, 0.076), step=0.002)
    plate = box_surface((0.003, -0.04, 0.03), (0.013, 0.04, 0.11), step=0.005)
    kin = KinematicModel("revolute", np.array([0.0, 1.0, 0.0]), np.array([0.002, 0.0, 0.072]), 0.65)
    g = ground_grasp(lever, kin, front=np.array([-1.0, 0.0, 0.0]), obstacles=plate)
    assert g.kind == "push" and g.mode == "hook"
    assert kin.radius(g.grasp[:3, 3]) >= 0.022  # two finger pads' half widths: leverage
    np.testing.assert_allclose(g.grasp[:3, 2], [1.0, 0.0, 0.0], atol=0.05)  # approached from the front
    # A door's bar handle has leverage: it is still pinched (test_door_bar_is_pinched_across_from_the_front).


def test_a_pinch_closing_along_a_nearby_revolute_axis_pivots_on_its_pads():
    # A pose at (x, 0, 0) approached along -x; its closing (TCP y) along the axis, or across it.
    def pinch(x: float, closing: np.ndarray) -> np.ndarray:
        return _grasp_pose(np.array([-1.0, 0.0, 0.0]), closing, np.array([x, 0.0, 0.0]))
    along, across = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    lever = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.6)
    assert pivots_in_pinch(pinch(0.03, along), lever)  # 3 cm from the axis: the pads pivot
    assert pivots_in_pinch(pinch(0.03, -along), lever)  # either way along it
    assert not pivots_in_pinch(pinch(0.03, across), lever)  # across it: the pads push the part round
    assert not pivots_in_pinch(pinch(0.30, along), lever)  # a door's level bar: the arc drags it
    slide = KinematicModel("prismatic", np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.3)
    assert not pivots_in_pinch(pinch(0.03, along), slide)


def test_a_grasp_whose_opening_path_jams_on_the_object_gives_way_to_a_clear_one():
    # The door's bar is pinched at its middle; a post standing where that hand will be at 40% of the
    # opening jams it (path_collisions), so a pinch nearer the bar's end, whose path is clear, is
    # planned instead. Without the post the middle pinch is first again.
    panel, bar, feet, kin = door_with_bar()
    part = np.concatenate([panel, bar, feet])
    front = np.array([-1.0, 0.0, 0.0])
    middle = ground_grasp(part, kin, front=front).grasp
    assert path_collisions(middle, kin, None) == 0
    hand = kin.carry(middle, 0.4 * kin.travel)
    center = hand[:3, 3] - 0.03 * hand[:3, 2]  # 3 cm behind the TCP: the palm
    post = center + np.random.default_rng(0).uniform(-0.01, 0.01, (200, 3))
    assert path_collisions(middle, kin, post) > COLLISION_TOLERANCE
    chosen = ground_grasp(part, kin, front=front, obstacles=post)
    assert path_collisions(chosen.grasp, kin, post) <= COLLISION_TOLERANCE
    assert chosen.kind == "handle" and np.linalg.norm(chosen.grasp[:3, 3] - middle[:3, 3]) > 0.02
    far = post + np.array([0.0, 0.0, 5.0])
    np.testing.assert_allclose(ground_grasp(part, kin, front=front, obstacles=far).grasp, middle)


def test_a_dragged_part_is_dragged_past_the_travel_a_pinch_would_stop_at():
    """Closed fingers slide along a part they drag, so the TCP's estimate runs ahead of the part: a
    hook never finishes (`hook_goal_fraction`), a pinch does at `goal_fraction`."""
    kin = KinematicModel("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.0)
    grasp = np.eye(4)
    grasp[:3, 3] = (0.3, 0.0, 0.5)
    finished = {}
    for mode in ("grasp", "hook"):
        c = InteractionController(grasp, kin, mode=mode)
        c._set_stage("open")
        c._held_at, c._held_rot = grasp[:3, 3].copy(), np.eye(3)
        for angle in (1.2, 2.1, 6.0):  # past goal_fraction (1.1), and far past
            tcp = rotation_about(kin.axis, angle) @ grasp[:3, 3]
            c.act(dict(tcp_pose=np.r_[tcp, 1.0, 0, 0, 0], gripper_opening=np.array([0.02]),
                       finger_contact=np.array([1.0, 1.0])))
            if c.stage == "done":
                finished[mode] = angle
                break
    assert finished == {"grasp": 1.2} and c.stage == "open"


def test_a_pinched_slide_is_pulled_past_a_short_travel_estimate_a_turn_would_stop_at():
    """A slide's limit ends its opening, so a pinched prismatic part finishes only at
    `prismatic_goal_fraction` of its (perceived) travel: 0.17 m perceived for a drawer that opens 0.37."""
    kin = KinematicModel("prismatic", np.array([-1.0, 0.0, 0.0]), np.zeros(3), 0.17)
    grasp = np.eye(4)
    grasp[:3, 3] = (0.3, 0.0, 0.5)
    c = InteractionController(grasp, kin)
    c._set_stage("open")
    c._held_at, c._held_rot = grasp[:3, 3].copy(), np.eye(3)
    held = dict(gripper_opening=np.array([0.02]), finger_contact=np.array([1.0, 1.0]))
    stages = []
    for pulled in (0.2, 0.3, 0.35):  # past goal_fraction (1.1 x 0.17), short of and past 2 x 0.17
        c.act(dict(held, tcp_pose=np.r_[grasp[:3, 3] + [-pulled, 0, 0], 1.0, 0, 0, 0]))
        stages.append(c.stage)
    assert c.config.goal_fraction * kin.travel < 0.2 and stages == ["open", "open", "done"]


def test_a_button_is_pressed_but_a_slide_the_hand_cannot_press_from_below_is_pinched():
    # A 2 x 1 x 1.2 cm knob on a panel facing -x, 4 cm above the ground, with 1.2 cm of travel
    # (under PRESS_TRAVEL_M). Pushed into the panel (+x) it is a button, pressed from the front.
    knob = box_surface((-0.01, -0.01, 0.034), (0.0, 0.01, 0.046), step=0.002)
    front = np.array([-1.0, 0.0, 0.0])
    button = KinematicModel("prismatic", np.array([1.0, 0.0, 0.0]), knob.mean(0), 0.012)
    g = ground_grasp(knob, button, front=front)
    assert g.mode == "press" and g.kind == "button"
    np.testing.assert_allclose(g.grasp[:3, 2], [1.0, 0.0, 0.0], atol=1e-6)
    # Sliding up (+z), its face at the back of the motion faces the ground 4 cm below: no hand
    # presses it from there, so it is pinched like any small part, never approached from below.
    slide = KinematicModel("prismatic", np.array([0.0, 0.0, 1.0]), knob.mean(0), 0.012)
    g = ground_grasp(knob, slide, front=front)
    assert g.mode == "grasp"
    assert g.grasp[2, 2] < 0.5  # the approach (TCP +z) does not point up


def _lid_with_handle(wall_x: float):
    """A 40 x 30 cm lid hinged about +y at its back (x = 0.2), so its front rises, with a 10 cm bar
    handle in front of it (x -0.23..-0.21), on a body whose front wall stands at x = wall_x."""
    lid = box_surface((-0.2, -0.15, 0.50), (0.2, 0.15, 0.52), step=0.01)
    handle = box_surface((-0.23, -0.05, 0.50), (-0.21, 0.05, 0.52), step=0.004)
    body = box_surface((wall_x, -0.15, 0.05), (0.2, 0.15, 0.495), step=0.01)
    kin = KinematicModel("revolute", np.array([0.0, 1.0, 0.0]), np.array([0.2, 0.0, 0.51]), 1.6)
    return np.concatenate([lid, handle]), handle, body, kin


def test_a_lid_is_lifted_from_under_its_handle_where_the_closed_fingers_fit():
    # Closed fingers under the handle lift the lid against gravity (form closure), where a pinch
    # holds it by friction only: the lifting hook comes first.
    part, handle, body, kin = _lid_with_handle(wall_x=-0.2)
    g = ground_grasp(part, kin, front=np.array([-1.0, 0.0, 0.0]), obstacles=body, handle_points=handle)
    assert g.kind == "hook" and g.mode == "hook"
    assert g.grasp[2, 3] < 0.50  # under the handle
    np.testing.assert_allclose(g.grasp[:3, 2], [1.0, 0.0, 0.0], atol=0.05)  # approached from the front
    # A body wall flush under the handle leaves no room for the fingertips there: the pinch wins.
    part, handle, body, kin = _lid_with_handle(wall_x=-0.215)
    g = ground_grasp(part, kin, front=np.array([-1.0, 0.0, 0.0]), obstacles=body, handle_points=handle)
    assert g.kind == "handle" and g.mode == "grasp"


def test_of_two_protruding_bars_the_one_with_the_leverage_is_pinched_first():
    # A washing machine's round window stands out as far as its handle, or farther; the handle is
    # at the door's edge. Here a bar 6 cm proud 15 cm from the hinge is what protrudes most, and
    # the 4 cm bar at the free edge (45 cm) is found on the door's rim: the edge bar comes first.
    panel, bar, feet, kin = door_with_bar()
    inner = box_surface((-0.08, 0.14, 0.9), (-0.06, 0.16, 1.1), step=0.004)
    inner_feet = np.concatenate([box_surface((-0.06, 0.145, z - 0.005), (-0.02, 0.155, z + 0.005), 0.003)
                                 for z in (0.92, 1.08)])
    part = np.concatenate([panel, bar, feet, inner, inner_feet])
    ranked = ground_grasps(part, kin, front=np.array([-1.0, 0.0, 0.0]))
    assert ranked[0].kind == "handle" and abs(ranked[0].grasp[1, 3] - 0.45) < 0.02
    assert any(abs(g.grasp[1, 3] - 0.15) < 0.02 for g in ranked)  # the inner bar is still offered


def _sparse_panel(step: float = 0.03) -> np.ndarray:
    """A 0.6 x 0.6 m horizontal panel at z = 0.5, sampled `step` apart with a little jitter, as a
    camera sees a table top: (M, 3)."""
    rng = np.random.default_rng(0)
    u = np.arange(-0.3, 0.3 + 1e-9, step)
    grid = np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
    grid += rng.uniform(-0.2, 0.2, grid.shape) * step
    return np.column_stack([grid, np.full(len(grid), 0.5)])


def test_densified_camera_surface_is_on_the_surface_and_as_dense_as_the_oracles():
    from agents.aotnet.policy import densify_surface
    from agents.oracle import OBJECT_SPACING_M

    sparse = _sparse_panel()
    dense = densify_surface(sparse)
    assert len(dense) > 30 * len(sparse)
    np.testing.assert_allclose(dense[:, 2], 0.5, atol=1e-9)  # on the tangent plane
    # Covered: every point of a fine grid inside the panel has a resampled point within the spacing.
    from scipy.spatial import cKDTree

    u = np.arange(-0.27, 0.27, 0.005)
    probe = np.column_stack([np.stack(np.meshgrid(u, u), -1).reshape(-1, 2), np.full(len(u) ** 2, 0.5)])
    assert cKDTree(dense).query(probe)[0].max() < 2 * OBJECT_SPACING_M
    # A dense cloud is left about as it is, and the cap holds.
    fine = _sparse_panel(step=0.003)
    assert len(densify_surface(fine)) < 1.2 * len(fine)
    assert len(densify_surface(sparse, max_points=5000)) <= 5000


def test_a_finger_through_a_sparse_panel_collides_once_the_panel_is_densified():
    # A grasp from above whose +y finger goes down through a table top seen 3 cm apart: between the
    # camera points it reads as free; on the resampled surface it collides.
    from agents.aotnet.policy import densify_surface

    sparse = _sparse_panel()
    grasp = np.eye(4)
    grasp[:3, :3] = np.stack([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], axis=1)  # approach -z, closing +y
    grasp[:3, 3] = (0.013, 0.0, 0.48)  # the +y finger (y 4-6.6 cm) spans z 0.48-0.525: through the panel
    assert gripper_collisions(grasp, sparse, sweep=0.0) <= COLLISION_TOLERANCE
    assert gripper_collisions(grasp, densify_surface(sparse), sweep=0.0) > COLLISION_TOLERANCE


def _door_as_a_camera_sees_it():
    """`door_with_bar`'s door as a 2048-point camera cloud sees it: its face about 3 cm apart, its
    bar handle by 3 points. (M, 3) and the joint."""
    _, _, _, kin = door_with_bar()
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(0.0, 0.501, 0.03), np.arange(0.5, 1.501, 0.03), indexing="ij"), -1).reshape(-1, 2)
    grid += rng.uniform(-0.2, 0.2, grid.shape) * 0.03
    face = np.column_stack([np.full(len(grid), -0.02), grid])
    bar = np.array([[-0.06, 0.45, 0.93], [-0.06, 0.45, 1.0], [-0.06, 0.45, 1.07]])
    return np.concatenate([face, bar]), kin


def test_a_pinch_through_the_parts_own_sparse_face_is_backed_off_on_its_resampled_surface():
    # A pinch of the bar planned 4 cm deep, so the open fingers reach into the door's face: between
    # the face's camera points 3 cm apart that reads as free. Checked against the part's surface
    # resampled as densely as the oracle's (`part_surface`), it is backed off to where the fingers
    # clear the face.
    from agents.aotnet.policy import densify_surface
    from agents.oracle import _least_obstructed_depth

    part, kin = _door_as_a_camera_sees_it()
    sweep = ControllerConfig().pregrasp_distance
    dense = densify_surface(part)
    through = _grasp_pose(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([-0.014, 0.45, 1.0]))
    assert gripper_collisions(through, part, sweep) <= COLLISION_TOLERANCE
    assert gripper_collisions(through, dense, sweep) > COLLISION_TOLERANCE
    hits, backed = _least_obstructed_depth(through, IndexedPoints(dense), sweep)
    assert hits <= COLLISION_TOLERANCE
    assert (backed[:3, 3] - through[:3, 3]) @ through[:3, 2] < -0.005  # backed off along the approach


def test_a_pinch_window_that_sees_only_the_face_behind_a_sparse_bar_is_no_pinch_of_it():
    # The same door: between the bar's three points (7 cm apart) a pinch window across the bar sees
    # only the face behind it. Such a window was once taken for the grip, and its pinch planned at
    # the face, through it (the resampled surface then backed it off, above). Now each pinch of the
    # bar is centred on a bar point, 6 mm under its front, and none of the first grasps goes
    # through the face, even checked against the camera points alone.
    from agents.aotnet.policy import densify_surface

    part, kin = _door_as_a_camera_sees_it()
    dense, sweep = densify_surface(part), ControllerConfig().pregrasp_distance
    grasps = ground_grasps(part, kin, np.array([-1.0, 0.0, 0.0]))
    bar_pinches = [g for g in grasps if g.kind == "handle" and abs(g.grasp[1, 3] - 0.45) < 0.01 and g.grasp[0, 3] < -0.03]
    assert {round(g.grasp[2, 3], 2) for g in bar_pinches} == {0.93, 1.0, 1.07}
    for g in bar_pinches:
        assert g.grasp[0, 3] == pytest.approx(-0.054, abs=1e-6)
        assert abs(g.grasp[:3, 1] @ [0.0, 0.0, 1.0]) < 0.1  # across the bar
    assert grasps[0] in bar_pinches
    assert gripper_collisions(grasps[0].grasp, dense, sweep) <= COLLISION_TOLERANCE


def _drawer_seen_from_above(seed: int = 0):
    """A drawer facing -x as the env's camera sees it from above at 2048 points: its 0.6 x 0.25 m
    front (x = 0) every 2 cm, its inside (the bottom and the back, x > 0) showing over the front's top
    edge, and a 5 cm bar handle 6 cm proud of the front seen at a slant, as a line of points receding
    from its front-most one (at depths 0, 1.9, 2.9 and 3.5 cm): (points (M, 3), the handle (4, 3),
    the drawer's kinematics)."""
    rng = np.random.default_rng(seed)
    y, z = np.meshgrid(np.arange(-0.3, 0.3, 0.02), np.arange(0.7, 0.95, 0.02), indexing="ij")
    front = np.stack([np.zeros(y.size), y.ravel(), z.ravel()], 1)
    inside = np.concatenate([np.stack([rng.uniform(0.02, 0.4, 60), rng.uniform(-0.28, 0.28, 60), np.full(60, 0.72)], 1),
                             np.stack([np.full(40, 0.4), rng.uniform(-0.28, 0.28, 40), rng.uniform(0.72, 0.93, 40)], 1)])
    handle = np.array([[-0.06, -0.008, 0.895], [-0.041, -0.02, 0.894], [-0.031, -0.017, 0.903], [-0.025, 0.013, 0.904]])
    points = np.concatenate([front + rng.normal(0, 0.002, front.shape), inside, handle])
    kin = KinematicModel("prismatic", np.array([-1.0, 0.0, 0.0]), np.zeros(3), 0.35)
    return points, handle, kin


def test_a_drawers_face_normal_is_found_from_an_opening_direction_10_degrees_off():
    points, _, _ = _drawer_seen_from_above()
    tilted = rotation_about(np.array([0.0, 0.0, 1.0]), np.deg2rad(12)) @ np.array([-1.0, 0.0, 0.0])
    normal = _face_normal(points, tilted)
    assert normal is not None and np.degrees(np.arccos(normal @ [-1.0, 0.0, 0.0])) < 1.0
    # Seen along a direction far off every face (60 degrees), there is no face to snap onto.
    far = rotation_about(np.array([0.0, 0.0, 1.0]), np.deg2rad(60)) @ np.array([-1.0, 0.0, 0.0])
    assert far @ [-1.0, 0.0, 0.0] < FACE_SNAP_COS and _face_normal(points, far) is None


def test_a_drawer_bar_seen_at_a_slant_is_pinched_along_an_opening_direction_10_degrees_off():
    # Along the tilted direction a corner of the wide front stands out further than the bar, and the
    # bar's front-most point stands only 1.9 cm over its next: no knob, and no second point in the
    # band. Measured from the front's face, with the band widened once, the bar is pinched.
    points, handle, kin = _drawer_seen_from_above()
    tilt = rotation_about(np.array([0.0, 0.0, 1.0]), np.deg2rad(12))
    estimate = KinematicModel("prismatic", tilt @ kin.axis, np.zeros(3), kin.travel)
    g = ground_grasp(points, estimate, front=np.array([-1.0, 0.0, 0.0]))
    assert np.linalg.norm(g.grasp[:3, 3] - handle[:2].mean(0)) < 0.03, g.grasp[:3, 3]


def test_a_low_slide_knob_beside_another_is_pinched_from_its_free_side_not_from_above():
    # A 2.4 cm wide, 1.2 cm deep, 1.4 cm tall knob 3 cm above the ground, facing -x and sliding up
    # 2 cm, with a neighbour 1.6 cm away along +y (a two-gang plate). From the front a level pinch's
    # open finger meets the neighbour, and a vertical one reaches under the ground. From above the
    # fingers are free, but the knob would be drawn out past their tips as it rises; from its free
    # side (-y) the knob moves across the fingers.
    knob = box_surface((-0.022, -0.012, 0.031), (-0.010, 0.012, 0.045), step=0.002)
    neighbour = box_surface((-0.022, 0.028, 0.031), (-0.010, 0.052, 0.045), step=0.002)
    slide = KinematicModel("prismatic", np.array([0.0, 0.0, 1.0]), knob.mean(0), 0.02)
    grasps = ground_grasps(knob, slide, front=np.array([-1.0, 0.0, 0.0]), obstacles=neighbour)
    assert grasps[0].mode == "grasp"
    np.testing.assert_allclose(grasps[0].grasp[:3, 2], [0.0, 1.0, 0.0], atol=1e-6)  # approached from -y
    assert any(g.grasp[2, 2] < -0.9 for g in grasps[1:])  # the pinch from above is still a fallback
