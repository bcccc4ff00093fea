"""The oracle: the paper's *Human* row, AOTs fitted to the ground truth, driving the shared controller.

1. **Kinematic AOT** from the URDF joint as loaded (`AOTEnv.joint_spec_world`): revolute (axis,
   pivot) or prismatic (direction), with its travel.
2. **Geometric AOT** of the grasped part: a template of `aot_core` is fitted with the Point2Mesh
   loss to the region the grasp closes on (a handle, a knob, a lid's rim; see 3; points sampled on
   the part's visual mesh), starting from its bounding box (`fit_geometric_aot`). Its vector is what
   `obs_mode="aot_gt"` returns.
3. **Grounding** (`ground_grasp`, shared with AOTNet's policy): candidate pinches of the part's
   handle (the visuals PartNet-Mobility labels `handle`, when the part has any; else what protrudes
   along the opening direction, the front or the axis, down to a knob seen as one point that stands
   `KNOB_MIN_PROUD_M` proud; for a prismatic part the opening direction is first snapped onto the
   normal of the face the part shows along it, `_face_normal`), of the whole part where it fits between the
   fingers (switches, levers), hooks behind a labelled handle, pushes of a small revolute part's
   end, and its free edge. They are ranked as `ground_grasps` documents: those the gripper reaches
   without sweeping through the object or the ground (`gripper_collisions`, a box model of the
   Panda hand) first, a hook that lifts a lid from under its handle before any pinch, pinches
   before hooks; the controller falls back down the list when a grasp fails. Levers are pinched
   near their far end, thin grips at half their thickness; buttons (travel under `PRESS_TRAVEL_M`)
   are pressed where a hand reaches the face behind their motion without going through the ground
   (`_press`), else grasped like any small part.
4. It calls `agents.controller.InteractionController`.

The oracle reads privileged state (the part's mesh and joint); the controller it calls does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.controller import ControllerConfig, InteractionController, KinematicModel, rotation_about

PRESS_TRAVEL_M = 0.015
"""Prismatic parts that travel less than this are pressed, not pulled."""
PROTRUSION_DEPTH_M = 0.012
"""Points within this of the part's most protruding point (along the opening direction) form the protrusion."""
PROTRUSION_MIN_DEPTH_M = 0.006
"""A top too wide to pinch, in one piece, is searched again in half the band, down to this (twice
the env clouds' depth noise, whose std is about 3 mm)."""
HANDLE_MAX_FRACTION = 0.6
"""A protrusion narrower than this fraction of the part (in its wider in-plane extent) is a handle."""
MIN_GRIP_POINTS = 2
"""Points a protrusion needs to be pinched: two give its position and the line it runs along. In the
env's 2048-point clouds a 15 cm lever on a 1.6 m door gets 2-3 points, and a small knob none or one
(a lone point is pinched as a knob if it stands `KNOB_MIN_PROUD_M` proud, see `_knob_pinches`)."""
KNOB_MIN_PROUD_M = 0.02
"""A lone point this far above the rest of the part is a knob, not depth noise (its std is about 3 mm
at 1 m, so 2 cm is over 6 sigma)."""
MAX_PINCH_WIDTH_M = 0.06
"""The Panda's fingers open 8 cm; a handle must be narrower than this across its short side."""
PART_SAMPLES = 16384
FINGER_DEPTH_M = 0.021
"""The TCP sits at most this far below the grip's outer surface, so the finger pads wrap it; a thinner
grip (a lever's arm) is pinched at half its thickness, where the pads (the last 2.5 cm of the fingers) meet it."""
MIN_FINGER_DEPTH_M = 0.006
GRIP_GAP_M = 0.005
"""Along the approach, a gap this wide in the points under the pinch ends the grip (free space behind a bar)."""


def fits_in_pinch(points: np.ndarray) -> bool:
    """Whether a part's points (M, 3) span no more than `MAX_PINCH_WIDTH_M` along every world axis
    (a switch's toggle or knob, a small lever: a part the fingers could close around whole)."""
    return bool(np.ptp(points, axis=0).max() <= MAX_PINCH_WIDTH_M)


@dataclass
class GroundedGrasp:
    """What the oracle hands to the controller."""

    grasp: np.ndarray
    """(4, 4) TCP pose at the grasp, world."""
    mode: str
    """`grasp`, `press` or `hook`."""
    region: np.ndarray
    """(M, 3) world points of the grasped region (the protrusion or the edge)."""
    kind: str
    """`handle`, `part`, `hook`, `push`, `edge` or `button`: how the grasp was found."""


def ground_truth_kinematics(env) -> KinematicModel:
    """The target joint from the simulator, in the world frame (`env` is an `AOTEnv`)."""
    spec = env.joint_spec_world()
    lower, upper = spec["joint_limits"]
    joint_type = "revolute" if spec["joint_type"][0] > 0.5 else "prismatic"
    return KinematicModel(joint_type, spec["joint_axis"], spec["joint_pivot"], float(upper - lower))


def part_points_world(env, n: int = PART_SAMPLES) -> np.ndarray:
    """(n, 3) points sampled on the moving part's visual mesh, in the world frame, at the current state."""
    return _sample_on_part(env, env.part_mesh(visual=True), n)


def _sample_on_part(env, mesh, n: int) -> np.ndarray:
    """(n, 3) points sampled (seed 0) on a mesh in the moving link's frame, moved to the world."""
    import trimesh

    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
    m = env.target_link.pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
    return np.asarray(pts, np.float64) @ m[:3, :3].T + m[:3, 3]


HANDLE_VISUAL_PREFIX = "handle"
"""PartNet-Mobility (and the procedural set) name a link's visuals `<part>-<index>`; a handle's part is `handle`."""


def handle_points_world(env, n: int = PART_SAMPLES // 4) -> np.ndarray | None:
    """(n, 3) points on the moving part's visuals labelled as its handle, world, current state; None
    if the part has no handle visual (many real objects name none)."""
    import sapien
    from mani_skill.utils.geometry.trimesh_utils import get_render_shape_meshes, merge_meshes

    comp = env.target_link._objs[0].entity.find_component_by_type(sapien.render.RenderBodyComponent)
    shapes = [s for s in comp.render_shapes if s.name.split("-")[0] == HANDLE_VISUAL_PREFIX] if comp else []
    mesh = merge_meshes([m for s in shapes for m in get_render_shape_meshes(s)]) if shapes else None
    if mesh is None or mesh.area <= 0:
        return None
    return _sample_on_part(env, mesh, n)


OBJECT_SPACING_M = 0.004
"""The rest of the object is sampled about this far apart (at least `PART_SAMPLES` points, at most
`OBJECT_MAX_SAMPLES`), so that `COLLISION_TOLERANCE` points are a graze everywhere: at a fixed 16384
points a cabinet's were 1.5 cm apart, a finger's footprint held about 3 of them, and a pinch whose
finger ran into the worktop's lip above a drawer's handle counted as free."""
OBJECT_MAX_SAMPLES = 262144


def object_points_world(env, spacing: float = OBJECT_SPACING_M) -> np.ndarray:
    """(n, 3) points on the object's links other than the moving part, world, current state, about
    `spacing` m apart (see `OBJECT_SPACING_M`)."""
    import trimesh

    mesh = env.links_mesh([link for link in env.object.links if link.name != env.target_link.name])
    if mesh is None:
        return np.zeros((0, 3))
    n = int(np.clip(np.ceil(mesh.area / spacing**2), PART_SAMPLES, OBJECT_MAX_SAMPLES))
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
    return np.asarray(pts, np.float64)


def _frame(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Rotation with z = approach and y = closing (orthogonalized): (3, 3)."""
    z = approach / np.linalg.norm(approach)
    y = closing - (closing @ z) * z
    if np.linalg.norm(y) < 1e-6:
        y = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def _grasp_pose(approach: np.ndarray, closing: np.ndarray, position: np.ndarray) -> np.ndarray:
    """(4, 4) TCP pose at `position` (3,) with the `_frame` of approach and closing."""
    grasp = np.eye(4)
    grasp[:3, :3] = _frame(approach, closing)
    grasp[:3, 3] = position
    return grasp


def _in_plane_axes(points: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA of points projected on the plane normal to `normal`: (long axis, short axis, extents (2,))."""
    flat = points - np.outer(points @ normal, normal)
    c = flat - flat.mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    long_axis = vt[0] - (vt[0] @ normal) * normal
    long_axis /= max(np.linalg.norm(long_axis), 1e-9)
    short_axis = np.cross(normal, long_axis)
    ext = np.array([np.ptp(c @ long_axis), np.ptp(c @ short_axis)])
    return long_axis, short_axis, ext


# --------------------------------------------------------------------------------------------- #
# The gripper's free space: a candidate grasp counts only if the open gripper can reach it
# --------------------------------------------------------------------------------------------- #
HAND_BOX_M = (np.array([-0.032, -0.104, -0.129]), np.array([0.032, 0.104, -0.037]))
"""The Panda hand in the TCP frame (x = y cross z, y = closing, z = approach), from ManiSkill's
collision mesh of `floating_panda_gripper`: (low (3,), high (3,))."""
FINGER_BOX_M = (np.array([-0.011, 0.040, -0.045]), np.array([0.011, 0.066, 0.0]))
"""The +y finger, fully open (the -y finger is its mirror). Its last 9 mm past the TCP are left out,
so touching the panel behind a shallow handle is not a collision."""
GROUND_Z_M = 0.0
"""Objects stand on the ground plane z = 0 (`aot_envs`); the hand must stay above it."""
GROUND_CLEARANCE_M = 0.005
COLLISION_TOLERANCE = 3
"""Sampled surface points the swept gripper may touch (sampling noise on a grazed edge)."""
PATH_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
"""Fractions of the joint's travel at which a grasp, carried with the part, is checked against the
rest of the object (`path_collisions`): up to the success threshold."""


def _gripper_boxes(closed: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
    lo, hi = FINGER_BOX_M
    if closed:  # the fingers' inner faces meet at y = 0
        shift = np.array([0.0, lo[1], 0.0])
        lo, hi = lo - shift, hi - shift
    mirror = np.array([1.0, -1.0, 1.0])
    other = (np.minimum(lo * mirror, hi * mirror), np.maximum(lo * mirror, hi * mirror))
    return [HAND_BOX_M, (lo, hi), other]


class IndexedPoints:
    """Points (K, 3) with a k-d tree, so that a gripper's collision count reads only those near it:
    the same count as on the bare array, in a fraction of the time on the oracle's dense samples of a
    whole cabinet (`OBJECT_SPACING_M`)."""

    def __init__(self, points: np.ndarray):
        from scipy.spatial import cKDTree

        self.points = np.asarray(points, np.float64).reshape(-1, 3)
        self._tree = cKDTree(self.points) if len(self.points) else None

    def __len__(self) -> int:
        return len(self.points)

    def within(self, center: np.ndarray, radius: float) -> np.ndarray:
        """The points (J, 3) within `radius` of `center` (3,)."""
        if self._tree is None:
            return self.points
        return self.points[self._tree.query_ball_point(center, radius)]


def _near(points: np.ndarray | IndexedPoints, center: np.ndarray, radius: float) -> np.ndarray:
    """Those of `points` that may lie within `radius` of `center`: all of a bare array, the nearby
    ones of an `IndexedPoints`."""
    return points.within(center, radius) if isinstance(points, IndexedPoints) else points


def _in_grasp_frame(grasp: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (K, 3) in the frame of grasp (4, 4): (K, 3)."""
    return (points - grasp[:3, 3]) @ grasp[:3, :3] if len(points) else np.zeros((0, 3))


def _count_in_box(local: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> int:
    """How many of the points local (K, 3) lie in the axis-aligned box [lo, hi]."""
    return int(np.all((local >= lo) & (local <= hi), axis=1).sum())


def gripper_collisions(grasp: np.ndarray, points: np.ndarray, sweep: float, closed: bool = False) -> int:
    """How many of `points` (K, 3) the gripper (open, or `closed` for a hook) passes through on its way
    from `sweep` m behind the grasp (4, 4) to the grasp, along its approach; a gripper that would go
    below the ground counts as colliding with every point (returns K + 1)."""
    rot, origin = grasp[:3, :3], grasp[:3, 3]
    boxes = [(lo - np.array([0.0, 0.0, sweep]), hi) for lo, hi in _gripper_boxes(closed)]
    corners = np.array([[x, y, z] for lo, hi in boxes for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if (corners @ rot.T + origin)[:, 2].min() < GROUND_Z_M + GROUND_CLEARANCE_M:
        return len(points) + 1
    # Every box lies within the sphere about the TCP through the farthest corner.
    local = _in_grasp_frame(grasp, _near(points, origin, float(np.linalg.norm(corners, axis=1).max())))
    return sum(_count_in_box(local, lo, hi) for lo, hi in boxes)


FINGER_TIP_M = 0.009
"""The fingers' length past the TCP, which `FINGER_BOX_M` leaves out."""


def fingertip_collisions(grasp: np.ndarray, points: np.ndarray) -> int:
    """How many of `points` (K, 3) the closed fingers at `grasp` (4, 4) overlap, their tips included
    (where a hook's fingers must find free space under a grip)."""
    _hand, *fingers = _gripper_boxes(closed=True)
    tip = np.array([0.0, 0.0, FINGER_TIP_M])
    reach = max(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi + tip))) for lo, hi in fingers)
    local = _in_grasp_frame(grasp, _near(points, grasp[:3, 3], float(reach)))
    return sum(_count_in_box(local, lo, hi + tip) for lo, hi in fingers)


def path_collisions(grasp: np.ndarray, kin: KinematicModel, obstacles: np.ndarray | None) -> int:
    """The most of `obstacles` (K, 3), the rest of the object, that the closed gripper holding the part
    at `grasp` (4, 4) overlaps at any of `PATH_FRACTIONS` of the opening (0 without obstacles): a hand
    that jams on a bucket's rim or a neighbouring handle as the part turns."""
    if obstacles is None or not len(obstacles):
        return 0
    return max(gripper_collisions(kin.carry(grasp, f * kin.travel), obstacles, 0.0, closed=True) for f in PATH_FRACTIONS)


FRONT_ALIGNMENT = 0.7
"""If the opening direction at the part's centre is within acos(this) of the part's front, protrusions
are sought along the opening direction first (doors, drawers); otherwise along the front first
(levers, toggles, lids)."""
FACE_SNAP_COS = 0.85
"""An outward direction within acos(this) of a thin part's face normal is snapped onto that normal,
so a protrusion is measured from the face (a door's opening direction leans off its face when the
hinge is behind the panel)."""
THIN_RATIO = 0.5
"""A part is a panel when its thinnest principal extent is under this fraction of the next one."""
FACE_BAND_M = 0.02
"""`_face_normal` fits its plane to the part's points within this of its outer surface along a direction."""
FACE_QUANTILE = 0.9
"""The outer surface along a direction is at this quantile of the points' heights, not their maximum,
which a handle standing out of the face holds."""
FACE_ITERATIONS = 4
FACE_SETTLED_COS = float(np.cos(np.deg2rad(1.0)))
"""A face normal has settled when a refit along it turns it by less than this (1 degree)."""


def _face_normal(points: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """The unit normal (3,) of the face a part's points (M, 3) show along `direction` (3,): a plane
    fitted to those within `FACE_BAND_M` of their `FACE_QUANTILE` height along it, refitted along its
    own normal until it settles (`FACE_SETTLED_COS`). None where fewer than 3 points lie in the band,
    the normal turns more than acos(`FACE_SNAP_COS`) from `direction`, or it does not settle in
    `FACE_ITERATIONS` fits (no one face there: a corner, a curved part)."""
    d = direction
    for _ in range(FACE_ITERATIONS):
        h = points @ d
        band = points[np.abs(h - np.quantile(h, FACE_QUANTILE)) < FACE_BAND_M]
        if len(band) < 3:
            return None
        normal = np.linalg.svd(band - band.mean(0), full_matrices=False)[2][2]
        normal = normal if normal @ d >= 0 else -normal
        if normal @ direction < FACE_SNAP_COS:
            return None
        settled = normal @ d > FACE_SETTLED_COS
        d = normal
        if settled:
            return d
    return None


def _outward_directions(points: np.ndarray, kin: KinematicModel, force: np.ndarray,
                        front: np.ndarray | None) -> list[np.ndarray]:
    """Unit directions to seek protrusions along (the approach comes against them), in preference
    order: the opening direction and the front (see `FRONT_ALIGNMENT`), then for revolute parts the
    axis from the side facing up or the front (levers and knobs are pinched from along their axis),
    for a prismatic part no wider than a pinch the two level directions across the front (a slide
    switch's knob, low on a plate that stands on the floor, is pinched from its sides: from the
    front the hand's closing must be vertical to hold it, and reaches under the floor)."""
    directions = [force]
    if front is not None and force @ front < FRONT_ALIGNMENT:
        front = np.asarray(front, np.float64)
        directions = [force, front] if kin.joint_type == "prismatic" else [front, force]
    if kin.joint_type == "revolute":
        side = np.array([0.0, 0.0, 1.0]) if abs(kin.axis[2]) > 0.5 else (front if front is not None else force)
        directions.append(kin.axis if kin.axis @ side >= 0 else -kin.axis)
    elif front is not None and fits_in_pinch(points):
        across = np.cross(front, [0.0, 0.0, 1.0])
        if np.linalg.norm(across) > 0.5:
            across /= np.linalg.norm(across)
            directions += [across, -across]
    _, rot, ext = _pca_frame(points)
    normal = rot[:, 0]
    if ext[0] < THIN_RATIO * ext[1]:
        directions = [np.sign(d @ normal) * normal if abs(d @ normal) > FACE_SNAP_COS else d for d in directions]
    elif kin.joint_type == "prismatic":
        # A drawer is no panel (its inside shows), but a handle still stands out of its front: measured
        # along an opening direction 10 degrees off, a corner of a wide front stands out further.
        faces = [_face_normal(points, d) for d in directions]
        directions = [d if n is None else n for d, n in zip(directions, faces)]
    return directions


RIM_QUANTILE = 0.75
"""A revolute part's rim: its points farther from the axis than this quantile of their distances."""


def _with_rim(points: np.ndarray, kin: KinematicModel) -> list[np.ndarray]:
    """The points, then for a revolute part their outer rim (most leverage, where handles sit)."""
    if kin.joint_type != "revolute":
        return [points]
    r = np.linalg.norm(np.cross(kin.axis, points - kin.pivot), axis=1)
    return [points, points[r >= np.quantile(r, RIM_QUANTILE)]]


def _protrusions(points: np.ndarray, kin: KinematicModel, outward: np.ndarray) -> list[np.ndarray]:
    """What stands out most along `outward` (points within `PROTRUSION_DEPTH_M` of the top) where it is
    narrower than the part (`HANDLE_MAX_FRACTION`): a handle, knob or rim, on the whole part and on
    its rim (`_with_rim`)."""
    _, _, part_ext = _in_plane_axes(points, outward)
    found = []
    for region in _with_rim(points, kin):
        h = region @ outward
        top = region[h >= h.max() - PROTRUSION_DEPTH_M]
        if len(top) == 1:
            found.append(top)  # maybe a knob seen as one point: `_pinches` judges how proud it stands
            continue
        if len(top) < MIN_GRIP_POINTS:
            continue
        _, _, top_ext = _in_plane_axes(top, outward)
        if top_ext[0] < HANDLE_MAX_FRACTION * part_ext.max() or top_ext[1] < HANDLE_MAX_FRACTION * part_ext.min():
            found.append(top)
    return found


GRIP_END_MARGIN_M = 0.02
"""A pinch slid along a grip for leverage stops this far from the grip's end (the finger pads are 2.2 cm wide)."""


def _grip_top_and_thickness(support: np.ndarray, center: np.ndarray, outward: np.ndarray, closing: np.ndarray,
                            grip: np.ndarray) -> tuple[float, float] | None:
    """(top, thickness) of the grip under a pinch at `center`, along `outward` (m): over the points
    of `support` (S, 3) between the finger pads, the highest, and how deep they go from it before
    free space (the first gap of `GRIP_GAP_M`). None if no point lies between the pads."""
    d = support - center
    near = (np.abs(d @ grip) < FINGER_PAD_HALF_WIDTH_M) & (np.abs(d @ closing) < MAX_PINCH_WIDTH_M / 2)
    h = np.sort(support[near] @ outward)[::-1]
    if len(h) == 0:
        return None
    gaps = np.flatnonzero(-np.diff(h) > GRIP_GAP_M)
    return float(h[0]), float(h[0] - (h[gaps[0]] if len(gaps) else h[-1]))


FINGER_PAD_HALF_WIDTH_M = 0.011
"""Half the width of a Panda finger pad (TCP x)."""


def _misses_grip(found: tuple[float, float] | None, top_floor: float) -> bool:
    """Whether a pinch window (`_grip_top_and_thickness`' answer) holds nothing of the grip: no point,
    or only points deeper than the fingers reach (`FINGER_DEPTH_M`) below the grip's front-most one
    (`top_floor`, m along the outward direction): the face behind a bar handle whose sparse points
    fell outside the pads. (Points of the grip itself can lie deeper than its top band: a bar seen
    at a slant shows its side.)"""
    return found is None or found[0] < top_floor


def _grip_continues_past_fingers(support: np.ndarray, center: np.ndarray, outward: np.ndarray, closing: np.ndarray,
                                 grip: np.ndarray, top: float, depth: float) -> bool:
    """Whether the grip under a pinch at `center` runs on along `closing` to where the open fingers
    come down (`FINGER_BOX_M`'s lane along the closing): any point of `support` (S, 3) there, within
    a pad's width of the closing line and above the fingertips (`depth` under the grip's `top`, less
    GRIP_GAP_M for noise). Then the fingers would close along a bar rather than across it. (On a
    sparse cloud the gripper's collision boxes, with their tolerance, catch too few of the bar's
    points to reject it.)"""
    d = support - center
    h = support @ outward
    across = np.abs(d @ closing)
    lane = (across >= FINGER_BOX_M[0][1]) & (across <= FINGER_BOX_M[1][1])
    return bool((lane & (np.abs(d @ grip) < FINGER_PAD_HALF_WIDTH_M) & (h <= top + GRIP_GAP_M)
                 & (h > top - depth + GRIP_GAP_M)).any())


def _pinches(region: np.ndarray, outward: np.ndarray, kin: KinematicModel,
             support: np.ndarray | None = None, band: float = PROTRUSION_DEPTH_M) -> list[tuple[np.ndarray, np.ndarray]]:
    """Pinch grasps (4, 4) of what `region` shows along `outward`, each with the points it closes on:
    approached against `outward`, closing across the top's short side (then its long side, then
    level with the ground) where the top is narrower than `MAX_PINCH_WIDTH_M` that way. Centred
    between the fingers; along the grip at its middle, then `GRIP_END_MARGIN_M` short of either end
    (a middle that is obstructed), or for a lever (a grip across a revolute axis) its far end first.
    The TCP goes half the grip's thickness (`_grip_top_and_thickness`, in `support` (S, 3), by
    default the region) under its top, within [`MIN_FINGER_DEPTH_M`, `FINGER_DEPTH_M`]. The top is
    what lies within `band` m of the highest point; one too wide to pinch, and in one piece, is
    searched again in half the band, down to `PROTRUSION_MIN_DEPTH_M`."""
    under = region if support is None else support  # what the fingers close on and around
    h = region @ outward
    top = region[h >= h.max() - band]
    if len(top) == 1:
        proud = _proud(under, top[0], outward)
        if proud >= KNOB_MIN_PROUD_M:
            return _knob_pinches(top[0], proud, outward, kin)
        # Not a knob: the front of a grip seen at a slant (a drawer's bar from above shows a line of
        # points receding from the camera), whose next points lie deeper than the band. Widened only
        # from the default band: a halved band widened again would halve again without end.
        if band == PROTRUSION_DEPTH_M and (h >= h.max() - 2 * band).sum() > 1:
            return _pinches(region, outward, kin, support, 2 * band)
        return []
    if len(top) < MIN_GRIP_POINTS:
        return []
    if _in_plane_axes(top, outward)[2].min() >= MAX_PINCH_WIDTH_M:
        # Too wide to pinch as a whole: the top may be several pieces (a wheel's hub and spokes,
        # a handle beside a panel's raised rim).
        pieces = _pieces(top, piece_gap(under))
        if len(pieces) > 1:
            return [p for piece in pieces for p in _pinches(piece, outward, kin, under, band)]
        # One piece (a bar beside a face that stands nearly as proud, on a washing-machine door):
        # what stands out most is in a shallower band.
        if PROTRUSION_MIN_DEPTH_M <= band / 2 < PROTRUSION_DEPTH_M:  # (not back from a widened band)
            return _pinches(top, outward, kin, under, band / 2)
        return []
    long_axis, short_axis, _ = _in_plane_axes(top, outward)
    top_floor = h.max() - FINGER_DEPTH_M  # a window whose highest point lies deeper sees no grip
    # Sampled sparser than the finger pads are wide, along the grip's length (its points' median gap).
    sparse = float(np.median(np.diff(np.sort(top @ long_axis)))) > 2 * FINGER_PAD_HALF_WIDTH_M
    closings = [short_axis, long_axis]
    level = np.cross(outward, [0.0, 0.0, 1.0])  # a level closing keeps the hand's wide side off the ground
    if np.linalg.norm(level) > 0.5:
        closings.append(level / np.linalg.norm(level))
    out = []
    for closing in closings:
        s_all = top @ closing
        if np.ptp(s_all) >= MAX_PINCH_WIDTH_M:
            continue
        grip = np.cross(outward, closing)
        s, u = top @ closing, top @ grip
        middle = top.mean(0) + ((s.max() + s.min()) / 2 - s.mean()) * closing + ((u.max() + u.min()) / 2 - u.mean()) * grip
        centers = [middle]
        if u.max() - u.min() > 2 * GRIP_END_MARGIN_M:
            half = (u.max() - u.min()) / 2 - GRIP_END_MARGIN_M
            ends = sorted([middle + half * grip, middle - half * grip], key=lambda p: -kin.radius(p))
            if kin.radius(ends[0]) - kin.radius(ends[1]) > GRIP_END_MARGIN_M:  # a lever: its end first
                centers = [ends[0], middle, ends[1]]
            else:
                centers += ends
        for center in centers:
            found = _grip_top_and_thickness(under, center, outward, closing, grip)
            if _misses_grip(found, top_floor) and sparse:
                # Nothing of the grip observed between the pads there because its points lie
                # farther apart than the pads are wide: centre on its nearest observed point. (On a
                # densely sampled grip such a window is a real gap, and the pinch is dropped.)
                center = top[np.argmin(np.linalg.norm(top - center, axis=1))]
                found = _grip_top_and_thickness(under, center, outward, closing, grip)
            if _misses_grip(found, top_floor):
                continue
            top_h, thickness = found
            depth = np.clip(thickness / 2, MIN_FINGER_DEPTH_M, FINGER_DEPTH_M)
            if _grip_continues_past_fingers(under, center, outward, closing, grip,
                                            top_h, depth):
                continue
            grasp = _grasp_pose(-outward, closing, center + (top_h - center @ outward - depth) * outward)
            out.append((grasp, top))
    return out + _turned_about_approach(out, outward, kin)


AXIAL_APPROACH_COS = 0.9
"""A pinch approached from above within acos(this) of a vertical revolute axis (a faucet's knob or
handle, from along its axis) ..."""
ROUND_RATIO = 1.5
"""... on a grip no longer than this many times its width (a knob, not a lever seen end on) ..."""
TURNED_CLOSINGS = 6
"""... may close across any direction, and every closing keeps the hand level: it is also offered
turned about its approach by multiples of pi / TURNED_CLOSINGS, so that `path_collisions` can pick a
hand that clears the rest of the object (a faucet's column) as the part turns. (Along a level axis
the closing was chosen to keep the hand's wide side off the ground; turned, a bucket handle's hub
pinch lost the handle.)"""


def _turned_about_approach(pinches: list[tuple[np.ndarray, np.ndarray]], outward: np.ndarray,
                           kin: KinematicModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """The turned copies of `pinches` ((grasp (4, 4), grip points) pairs) of a round grip approached from
    above along a vertical revolute axis (see `TURNED_CLOSINGS`); none otherwise."""
    from_above_along_axis = abs(outward @ kin.axis) >= AXIAL_APPROACH_COS and outward[2] >= AXIAL_APPROACH_COS
    if kin.joint_type != "revolute" or not from_above_along_axis:
        return []
    out = []
    for grasp, grip in pinches:
        if len(grip) < 3:
            continue
        long_ext, short_ext = _in_plane_axes(grip, outward)[2]
        if long_ext > ROUND_RATIO * short_ext:
            continue
        for k in range(1, TURNED_CLOSINGS):
            turned = grasp.copy()
            turned[:3, :3] = rotation_about(grasp[:3, 2], np.pi * k / TURNED_CLOSINGS) @ grasp[:3, :3]
            out.append((turned, grip))
    return out


def _proud(support: np.ndarray, point: np.ndarray, outward: np.ndarray) -> float:
    """How far `point` (3,) stands above the other points of `support` (S, 3) along `outward`, m."""
    h = support @ outward
    others = h[np.linalg.norm(support - point, axis=1) > 1e-9]
    return float(point @ outward - others.max()) if len(others) else 0.0


def _knob_pinches(point: np.ndarray, proud: float, outward: np.ndarray,
                  kin: KinematicModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """Pinches of a knob seen as one `point` (3,) standing `proud` m above the rest of the part: centred
    on it, approached against `outward`, as deep under it as it stands proud (less `GRIP_GAP_M`, within
    [`MIN_FINGER_DEPTH_M`, `FINGER_DEPTH_M`]). One point shows no direction to close along, so the
    closing is across a revolute axis (a handle bar usually runs along its hinge), then level."""
    closings = []
    if kin.joint_type == "revolute":
        closings.append(np.cross(outward, kin.axis))
    closings.append(np.cross(outward, [0.0, 0.0, 1.0]))
    depth = float(np.clip(proud - GRIP_GAP_M, MIN_FINGER_DEPTH_M, FINGER_DEPTH_M))
    out = []
    for closing in closings:
        if np.linalg.norm(closing) < 0.5:
            continue
        grasp = _grasp_pose(-outward, closing / np.linalg.norm(closing), point - depth * outward)
        out.append((grasp, point[None]))
    return out


HOOK_CLEARANCE_M = 0.014
"""A hook's TCP sits this far behind the grip (against the opening direction): half a finger pad and a margin."""


def _hooks(region: np.ndarray, outward: np.ndarray, kin: KinematicModel,
           support: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Hooks (4, 4) behind what `region` shows along `outward`, each with the points it drags: closed
    fingers approached against `outward` to the middle of the grip's depth, just behind the grip
    against the opening direction, the hand's thin side along that direction."""
    h = region @ outward
    top = region[h >= h.max() - PROTRUSION_DEPTH_M]
    if len(top) < MIN_GRIP_POINTS:
        return []
    force = kin.force_direction(top.mean(0))
    force = force - (force @ outward) * outward
    if np.linalg.norm(force) < 1e-6:
        return []
    force /= np.linalg.norm(force)
    closing = np.cross(outward, force)
    found = _grip_top_and_thickness(support, top.mean(0), outward, force, closing)
    if found is None:
        return []
    top_h, thickness = found
    behind = top.mean(0) + ((top @ force).min() - top.mean(0) @ force - HOOK_CLEARANCE_M) * force
    depth = np.clip(thickness / 2, MIN_FINGER_DEPTH_M, FINGER_DEPTH_M)
    grasp = _grasp_pose(-outward, closing, behind + (top_h - behind @ outward - depth) * outward)
    hooks = [(grasp, top)]
    # The same hook with the hand level (its wide side horizontal), unless it is already: a tilted
    # hand beside a faucet's low lever would reach under the floor, a level one does not.
    level = np.cross(-outward, [0.0, 0.0, 1.0])
    level_norm = np.linalg.norm(level)
    if level_norm > 0.5 and abs(level @ closing) / level_norm <= LEVEL_COS:
        hooks.append((_grasp_pose(-outward, level / level_norm, grasp[:3, 3]), top))
    return hooks


LEVEL_COS = 0.98
"""A hook whose closing lies within acos(this) of level is level already."""


PIECE_GAP_M = 0.008
"""Points closer than this belong to the same piece of a protrusion, on densely sampled surfaces ..."""
PIECE_GAP_SPACINGS = 1.5
"""... and on sparse ones, points closer than this many times the surface's sampling spacing (the median
distance of its points to their nearest neighbour, `piece_gap`). A camera cloud samples a cabinet's
door about 1 cm apart: at a fixed 8 mm gap every piece of a door's protruding top was a point or two,
each dropped, and its handle went unseen (an AOTNet table door grasped from the side). The oracle's
mesh samples lie 2-7 mm apart (median 2 mm on the procedural test and dev parts): its gap stays 8 mm
but on the largest doors (up to 10 mm)."""


def piece_gap(support: np.ndarray) -> float:
    """The gap (m) within which points of a protrusion on the surface sampled by `support` (S, 3) connect."""
    from scipy.spatial import cKDTree

    if len(support) < 2:
        return PIECE_GAP_M
    nearest = cKDTree(support).query(support, k=2)[0][:, 1]
    return max(PIECE_GAP_M, PIECE_GAP_SPACINGS * float(np.median(nearest)))


def _pieces(points: np.ndarray, gap: float = PIECE_GAP_M) -> list[np.ndarray]:
    """The connected pieces of a point set (M, 3) (neighbours within `gap` m), largest first, each of at
    least 4 points."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    graph = cKDTree(points).sparse_distance_matrix(cKDTree(points), gap, output_type="coo_matrix")
    n, labels = connected_components(graph, directed=False)
    pieces = [points[labels == k] for k in range(n)]
    return sorted([p for p in pieces if len(p) >= 4], key=len, reverse=True)


def ground_grasp(points: np.ndarray, kin: KinematicModel, front: np.ndarray | None = None,
                 obstacles: np.ndarray | None = None, handle_points: np.ndarray | None = None) -> GroundedGrasp:
    """The best of `ground_grasps`."""
    return ground_grasps(points, kin, front, obstacles, handle_points)[0]


SHORT_LEVER_FRACTION = 0.75
"""A pinch of a protrusion with less than this fraction of the best handle pinch's leverage (its
distance from a revolute axis; labelled handles and protrusions alike) comes after the others of
its kind, depth and path: a washing machine's round door window stands out as far as its handle,
but the handle is at the door's edge.
Pinches along one handle bar have near-equal leverage, so this leaves them in their order."""

DISTINCT_GRASP_M = 0.03
"""Two grasps whose positions lie closer than this, with approaches within acos(`DISTINCT_APPROACH_COS`),
are the same attempt: a fallback must differ by more (the next pinch 1 cm along the same bar fails
the way the first did)."""
DISTINCT_APPROACH_COS = 0.7


PIVOT_CLOSING_COS = 0.7
"""A pinch whose closing lies within acos(this) of a revolute axis, nearer the axis than the
controller's `orientation_radius`, holds the part only by its pads' friction about that axis."""


def pivots_in_pinch(grasp: np.ndarray, kin: KinematicModel) -> bool:
    """Whether a pinch (4, 4) turns about its pads instead of turning the part: it closes along a
    revolute axis (`PIVOT_CLOSING_COS`) within `orientation_radius` of it, where the controller
    measures the part's travel by the hand's turn (the lever of procedural switch 100020 stayed at
    0 while the hand turned 0.7 rad, and the opening ended "done")."""
    if kin.joint_type != "revolute":
        return False
    near = kin.radius(grasp[:3, 3]) < ControllerConfig().orientation_radius
    return bool(near and abs(grasp[:3, 1] @ kin.axis) > PIVOT_CLOSING_COS)


def drop_repeats(grasps: list[GroundedGrasp]) -> list[GroundedGrasp]:
    """`grasps` without those that repeat an earlier one (`DISTINCT_GRASP_M`), order kept."""
    kept: list[GroundedGrasp] = []
    for g in grasps:
        if all(np.linalg.norm(g.grasp[:3, 3] - k.grasp[:3, 3]) >= DISTINCT_GRASP_M
               or g.grasp[:3, 2] @ k.grasp[:3, 2] < DISTINCT_APPROACH_COS for k in kept):
            kept.append(g)
    return kept


def ground_grasps(points: np.ndarray, kin: KinematicModel, front: np.ndarray | None = None,
                  obstacles: np.ndarray | None = None, handle_points: np.ndarray | None = None,
                  part_surface: np.ndarray | None = None) -> list[GroundedGrasp]:
    """Grasps on the part, best first, from its surface points (M, 3), its joint and the horizontal
    direction its object faces (`AOTEnv.front`; see the module docstring). `obstacles` (K, 3): points
    of the rest of the object. `handle_points` (H, 3): points of the part known to be its handle (the
    oracle's labelled visuals), tried first. `part_surface` (P, 3): the part's surface sampled as
    densely as `obstacles`, for the free-space checks (default: `points`).

    Candidates, in order: pinches of a handle (the labelled one, then what protrudes along each
    outward direction, `_outward_directions`), of the whole part where it is small enough (a switch,
    a lever), hooks behind the labelled handle (`_hooks`), pushes of a small revolute part's
    front-most end with closed fingers (hooks of the whole part), then the part's free edge.

    Those the gripper reaches without sweeping through the object or the ground (`gripper_collisions`),
    at their planned depth or backed off (`_least_obstructed_depth`), come first, ordered by: a hook
    that lifts the part from under its handle (`_lifts`: a lid, a bucket handle), with room for the
    closed fingers there, tips included (`fingertip_collisions`), first (a pinch's friction lost heavy
    lids as they rose: on the procedural test split the hook opened 3 trash-can lids that pinches had
    not, and lost none); then pinches before hooks (a hook is for a handle no pinch reaches: on three
    procedural washing-machine doors the hook lost the handle at 3% open, and a backed-off pinch
    opened them); with leverage before without (a pinch that closes along a revolute axis near it
    has none: `pivots_in_pinch`); an opening path clear of the rest of the object
    (`path_collisions`) before one that jams; planned depth before backed off; then kind, a protrusion's leverage (`SHORT_LEVER_FRACTION`:
    labelled handles keep their place), for a part no wider than a pinch one it moves across before
    one it is drawn out of the fingertips by (`_pulled_out`), and candidate order. The rest follow by how obstructed they
    are. A grasp that repeats a better one is dropped (`drop_repeats`): the list is
    what the controller falls back on when a grasp fails.
    """
    centroid = points.mean(0)
    force = kin.force_direction(centroid)
    if np.linalg.norm(force) < 1e-6:
        raise ValueError("the part's centroid lies on its revolute axis; no opening direction to grasp along")
    if kin.joint_type == "prismatic" and kin.travel < PRESS_TRAVEL_M:
        # A button moves along its axis as it opens, so its exposed face is the one at the back
        # of the motion: press that face along the axis.
        press = _press(points, force)
        if press is not None:
            return [press]
        # No hand reaches that face without going through the ground (a switch that slides up
        # would be pressed from below): grasp the part like any other small part.
    directions = _outward_directions(points, kin, force, front)
    candidates: list[tuple[int, GroundedGrasp]] = []  # (kind rank, grasp)
    if handle_points is not None and len(handle_points) >= 4:
        candidates += [(0, GroundedGrasp(g, "grasp", r, "handle")) for d in directions for g, r in _pinches(handle_points, d, kin)]
    labelled = len(candidates)
    for d in directions:
        for top in _protrusions(points, kin, d):
            candidates += [(0, GroundedGrasp(g, "grasp", r, "handle")) for g, r in _pinches(top, d, kin, points)]
    candidates += [(1, GroundedGrasp(g, "grasp", r, "part")) for d in directions for g, r in _pinches(points, d, kin)]
    # A labelled handle the fingers cannot pinch (the hand would hit the ground or the object) is
    # hooked. (Not a mere protrusion: behind a flush door's rim there is no room for the fingers.)
    if handle_points is not None and len(handle_points) >= 4:
        candidates += [(2, GroundedGrasp(g, "hook", r, "hook")) for d in directions for g, r in _hooks(handle_points, d, kin, points)]
    # A small revolute part (no wider than a pinch: a toggle, a rocker) is also pushed at its
    # front-most end with closed fingers: a pinch within a finger pad of its axis turns inside the
    # fingers. (Pushes are for small parts only: on a door they came before its edge and opened less.)
    small = fits_in_pinch(points)
    if kin.joint_type == "revolute" and small:
        candidates += [(2, GroundedGrasp(g, "hook", r, "push")) for d in directions for g, r in _hooks(points, d, kin, points)]
    candidates += [(3, _edge_grasp(points, kin, directions[0]))]
    surface = points if part_surface is None else part_surface
    blockers = IndexedPoints(surface if obstacles is None or not len(obstacles) else np.concatenate([surface, obstacles]))
    obstacles = IndexedPoints(obstacles) if obstacles is not None and len(obstacles) else None
    sweep = ControllerConfig().pregrasp_distance

    handle_lever = max((kin.radius(g.grasp[:3, 3]) for _, g in candidates if g.kind == "handle"), default=0.0)
    ranked = []  # (sort key, grasp)
    for index, (rank, g) in enumerate(candidates):
        hits, grasp = _least_obstructed_depth(g.grasp, blockers, sweep, closed=g.mode == "hook")
        # No leverage: a grasp within a finger pad's width of a revolute axis (a faucet's hub, a
        # pinched toggle) turns inside the fingers, so a small part's push at its end comes first;
        # so does a pinch near the axis that closes along it (`pivots_in_pinch`).
        # (Preferring leverage more broadly moved door grasps off their handles.)
        no_leverage = kin.joint_type == "revolute" and (
            kin.radius(grasp[:3, 3]) < 2 * FINGER_PAD_HALF_WIDTH_M
            or (g.mode == "grasp" and pivots_in_pinch(grasp, kin)))
        # Among what protrudes, a handle is where the leverage is (`SHORT_LEVER_FRACTION`).
        short_lever = (g.kind == "handle" and index >= labelled
                       and kin.radius(g.grasp[:3, 3]) < SHORT_LEVER_FRACTION * handle_lever)
        if hits <= COLLISION_TOLERANCE:  # the docstring's order: lift, pinch, leverage, clear path, depth, kind
            jams = path_collisions(grasp, kin, obstacles) > COLLISION_TOLERANCE
            lifts = g.kind == "hook" and _lifts(grasp, kin) and fingertip_collisions(grasp, blockers) <= COLLISION_TOLERANCE
            key = (0, not lifts, g.kind == "hook", no_leverage, jams, grasp is not g.grasp, rank, short_lever,
                   small and _pulled_out(grasp, kin), index)
        else:
            key = (1, hits, rank, no_leverage, index)
        ranked.append((key, GroundedGrasp(grasp, g.mode, g.region, g.kind)))
    ranked.sort(key=lambda r: r[0])
    return drop_repeats([g for _, g in ranked])


PULLED_OUT_COS = 0.7
"""A pinch pulls its part out of the fingers' open end when the opening motion at the grasp lies
within acos(this) of the way back along its approach."""


def _pulled_out(grasp: np.ndarray, kin: KinematicModel) -> bool:
    """Whether the part's opening at `grasp` (4, 4) draws it out past the fingertips (see
    `PULLED_OUT_COS`): a part no wider than a pinch is then held only where the pads' tips overlap it
    (a slide knob pinched from above, which the fingers slid off as they rose), so among otherwise
    equal grasps of a small part, one that it moves across comes first."""
    return bool(kin.force_direction(grasp[:3, 3]) @ -grasp[:3, 2] > PULLED_OUT_COS)


def _press(points: np.ndarray, force: np.ndarray) -> GroundedGrasp | None:
    """A press of a button's points (M, 3) along its opening direction `force`: the face at the back
    of the motion, pushed with closed fingers, closing across the face's short side, then its long
    side, then level. None if every such hand would sweep through the ground."""
    h = points @ force
    face = points[h <= h.min() + PROTRUSION_DEPTH_M]
    long_axis, short_axis, _ = _in_plane_axes(points, force)
    sweep = ControllerConfig().pregrasp_distance
    for closing in (short_axis, long_axis, np.cross(force, [0.0, 0.0, 1.0])):
        if np.linalg.norm(closing) < 0.5:  # level is undefined for a vertical press
            continue
        grasp = _grasp_pose(force, closing / np.linalg.norm(closing), face.mean(0))
        if gripper_collisions(grasp, np.zeros((0, 3)), sweep) == 0:
            return GroundedGrasp(grasp, "press", face, "button")
    return None


LIFT_COS = 0.7
"""A hook lifts when the part's opening motion at the grasp is within acos(this) of straight up ..."""
ACROSS_COS = 0.3
"""... and the hook is approached across that motion (|approach . motion| under this), its closed
fingers under the grip."""


def _lifts(grasp: np.ndarray, kin: KinematicModel) -> bool:
    """Whether closed fingers at `grasp` (4, 4), dragged along the opening, lift the part from under its
    grip (see `LIFT_COS`)."""
    motion = kin.force_direction(grasp[:3, 3])
    return bool(motion[2] > LIFT_COS and abs(grasp[:3, 2] @ motion) < ACROSS_COS)


RETREAT_STEP_M = 0.004
"""A grasp whose gripper path is obstructed is backed off along its approach in steps of this ..."""
MAX_RETREAT_M = FINGER_DEPTH_M
"""... up to this far: the TCP at the grip's top, the finger pads still around its outer part."""


def _least_obstructed_depth(grasp: np.ndarray, blockers: np.ndarray, sweep: float,
                            closed: bool = False) -> tuple[int, np.ndarray]:
    """(collisions, grasp): the grasp as planned if the gripper reaches it freely, else backed off along
    its approach (by `RETREAT_STEP_M`, at most `MAX_RETREAT_M`) to the first depth where it does
    (a hand that would touch the panel beside a shallow handle), else as planned."""
    hits = gripper_collisions(grasp, blockers, sweep, closed)
    if hits <= COLLISION_TOLERANCE:
        return hits, grasp
    for retreat in np.arange(RETREAT_STEP_M, MAX_RETREAT_M + 1e-9, RETREAT_STEP_M):
        backed = grasp.copy()
        backed[:3, 3] -= retreat * grasp[:3, 2]
        backed_hits = gripper_collisions(backed, blockers, sweep, closed)
        if backed_hits <= COLLISION_TOLERANCE:
            return backed_hits, backed
    return hits, grasp


def _edge_grasp(points: np.ndarray, kin: KinematicModel, outward: np.ndarray) -> GroundedGrasp:
    """Pinch the part's free edge across its thickness (the edge farthest from a revolute axis, or
    the edge farthest along the opening direction for a prismatic part)."""
    if kin.joint_type == "revolute":
        radial = np.cross(outward, kin.axis)
        radial -= (radial @ outward) * outward
        if (points.mean(0) - kin.pivot) @ radial < 0:
            radial = -radial
    else:
        radial = _in_plane_axes(points, outward)[0]
        # The edge on the side facing up if there is one (easier to reach), else the first PCA axis.
        if abs(radial[2]) < 0.5 and abs(np.cross(outward, radial)[2]) > abs(radial[2]):
            radial = np.cross(outward, radial)
        if radial[2] < 0:
            radial = -radial
    if np.linalg.norm(radial) < 1e-6:  # opening along the axis itself: any in-plane direction is an edge
        radial = _in_plane_axes(points, outward)[0]
    radial /= np.linalg.norm(radial)
    d = points @ radial
    edge = points[d >= d.max() - 0.02]
    center = edge.mean(0)
    center = center - radial * 0.01  # finger pads 1 cm onto the panel
    grasp = _grasp_pose(-radial, outward, center)
    return GroundedGrasp(grasp, "grasp", edge, "edge")


class Oracle:
    """Ground-truth AOT agent for one `AOTEnv` episode: call `reset(env)` after each env reset,
    then `act(obs)` each step."""

    def __init__(self):
        self.controller: InteractionController | None = None
        self.grounded: GroundedGrasp | None = None

    def reset(self, env) -> None:
        base = getattr(env, "sim_env", env)
        base = getattr(base, "unwrapped", base)
        base = getattr(base, "sim_env", base)
        kin = ground_truth_kinematics(base)
        # No fallback grasps: the ground truth's best grasp is retried, not abandoned (falling back
        # lost a real bucket handle that swings away when touched, and helped no oracle episode).
        self.grounded = ground_grasp(part_points_world(base), kin, base.front, object_points_world(base),
                                     handle_points_world(base))
        self.kinematics = kin
        self.controller = InteractionController(self.grounded.grasp, kin, mode=self.grounded.mode)

    def act(self, obs: dict) -> np.ndarray:
        if self.controller is None:
            raise RuntimeError("Oracle.act before Oracle.reset(env)")
        return self.controller.act(obs)


class OracleAgent(Oracle):
    """The evaluator's `oracle` policy (`agents.evaluation.Agent`): privileged, so the evaluator
    hands it the env at reset to read the ground truth."""

    privileged = True

    def reset(self, obs: dict, info: dict, env=None) -> None:  # type: ignore[override]
        if env is None:
            raise ValueError("the oracle reads ground truth: call reset(obs, info, env=env)")
        super().reset(env)

    def act(self, obs: dict, info: dict | None = None) -> np.ndarray:  # type: ignore[override]
        return super().act(obs)

    def episode_metrics(self) -> dict:
        return {"grasp_kind": self.grounded.kind, "regrasps": self.controller.regrasps}


def run_episode(env, seed: int | None = None, options: dict | None = None, max_steps: int | None = None) -> dict:
    """Roll the oracle out in a `gym.make("AOT/...")` env; returns the final info plus `steps`."""
    obs, info = env.reset(seed=seed, options=options)
    oracle = Oracle()
    oracle.reset(env.unwrapped)
    steps = 0
    limit = max_steps or 10**9
    success = False
    while steps < limit:
        obs, _, terminated, truncated, info = env.step(oracle.act(obs))
        steps += 1
        success = success or info["success"]
        if terminated or truncated:
            break
    return dict(info, success=bool(success), steps=steps, grasp_kind=oracle.grounded.kind,
                regrasps=oracle.controller.regrasps)


# --------------------------------------------------------------------------------------------- #
# Geometric AOT fit (what `obs_mode="aot_gt"` returns)
# --------------------------------------------------------------------------------------------- #
FIT_TEMPLATES = ("cuboid", "cylinder")
"""Basic templates fitted to the grasped region; the lowest Point2Mesh loss wins."""
FIT_STEPS = 25
FIT_LR = 0.003


def _pca_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(center (3,), rotation (3, 3) whose columns are the principal axes, right-handed, longest last,
    extents (3,) along those columns)."""
    center = (points.max(0) + points.min(0)) / 2
    _, _, vt = np.linalg.svd(points - points.mean(0), full_matrices=False)
    rot = vt[::-1].T.copy()  # columns: smallest, middle, largest variance
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    local = (points - center) @ rot
    center = center + rot @ ((local.max(0) + local.min(0)) / 2)
    local = (points - center) @ rot
    return center, rot, np.maximum(np.ptp(local, axis=0), 1e-3)


def fit_geometric_aot(points: np.ndarray, templates: tuple[str, ...] = FIT_TEMPLATES, steps: int = FIT_STEPS) -> dict:
    """Fit basic AOTs to a region's points (M, 3) with the Point2Mesh loss, from its bounding box.

    Returns dict(template, params (P,), pose (4, 4), loss): the template with the lowest loss.
    """
    import torch

    import aot_core

    center, rot, ext = _pca_frame(points)
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, center
    pts = torch.as_tensor(points, dtype=torch.float32)[None]
    pose_t = torch.as_tensor(pose, dtype=torch.float32)[None]
    best = None
    for name in templates:
        t = aot_core.get(name)
        if name == "cuboid":
            init = ext
        elif name == "cylinder":  # axis along the template's z = the longest principal axis
            init = np.array([max(ext[0], ext[1]) / 2, ext[2]])
        else:
            raise ValueError(f"no bounding-box initialisation for template {name!r}; fit one of {FIT_TEMPLATES}")
        low, high = t.param_low.detach(), t.param_high.detach()
        p = torch.as_tensor(init, dtype=torch.float32)[None].clamp(low, high).clone().requires_grad_(True)
        shift = torch.zeros(1, 3, requires_grad=True)
        opt = torch.optim.Adam([p, shift], lr=FIT_LR)
        with torch.enable_grad():  # a descent, also when called under no_grad (a torchrl collector)
            for _ in range(steps):
                opt.zero_grad()
                m = pose_t.clone()
                m[:, :3, 3] = m[:, :3, 3] + shift
                loss = aot_core.point2mesh_loss(t, p.clamp(low, high), pts, pose=m).mean()
                loss.backward()
                opt.step()
        with torch.no_grad():
            m = pose_t.clone()
            m[:, :3, 3] += shift
            params = p.clamp(low, high)
            loss = float(aot_core.point2mesh_loss(t, params, pts, pose=m).mean())
        if best is None or loss < best["loss"]:
            best = dict(template=name, params=params[0].numpy(), pose=m[0].numpy().astype(np.float64), loss=loss)
    return best


def ground_truth_aot_vector(env) -> np.ndarray:
    """The oracle's AOT vector of the env's target part (the `aot_gt` observation): (D,) float32.

    `env` is an `AOTEnv` right after its goal clouds were rendered (the part at 0%).
    """
    from aot_envs.observations import aot_vector_layout, encode_aot

    # The part at 0% is the same every episode of an instance: fit once per instance.
    cache = env.__dict__.setdefault("_aot_gt_cache", {})
    if env.instance.key in cache:
        env.aot_gt_fit = cache[env.instance.key][1]
        return cache[env.instance.key][0]
    kin = ground_truth_kinematics(env)
    grounded = ground_grasp(part_points_world(env), kin, env.front, object_points_world(env), handle_points_world(env))
    # A region too small to fit (a sliver of an edge) is replaced by the whole part.
    region = grounded.region if len(grounded.region) >= 8 else part_points_world(env)
    fit = fit_geometric_aot(region)
    env.aot_gt_fit = fit
    spec = env.joint_spec_world()
    vec = encode_aot(aot_vector_layout(), fit["template"], fit["params"], fit["pose"], kin.joint_type,
                     spec["joint_axis"], spec["joint_pivot"], spec["joint_limits"])
    cache[env.instance.key] = (vec, fit)
    return vec
