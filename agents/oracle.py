"""The oracle: the paper's *Human* row, AOTs fitted to the ground truth, driving the shared controller.

1. **Kinematic AOT** from the URDF joint as loaded (`AOTEnv.joint_spec_world`): revolute (axis,
   pivot) or prismatic (direction), with its travel.
2. **Geometric AOT** of the grasped part: the part's surface (points sampled on its visual mesh) is
   searched for what protrudes along the opening direction (a handle, a knob, a lid's rim); a
   template of `aot_core` is fitted to that region with the Point2Mesh loss, starting from its
   bounding box (`fit_geometric_aot`). Its vector is what `obs_mode="aot_gt"` returns.
3. **Grounding**: the grasp pose comes from the protrusion (a pinch across its short side, approached
   against the opening direction); where nothing protrudes it is an edge grasp on the part's
   free edge (the edge farthest from a revolute axis); buttons (travel under `PRESS_TRAVEL_M`) are
   pressed.
4. It calls `agents.controller.InteractionController`.

The oracle reads privileged state (the part's mesh and joint); the controller it calls does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.controller import InteractionController, KinematicModel

PRESS_TRAVEL_M = 0.015
"""Prismatic parts that travel less than this are pressed, not pulled."""
PROTRUSION_DEPTH_M = 0.012
"""Points within this of the part's most protruding point (along the opening direction) form the protrusion."""
HANDLE_MAX_FRACTION = 0.6
"""A protrusion narrower than this fraction of the part (in its wider in-plane extent) is a handle."""
APPROACH_CLEARANCE_M = 0.03
"""Radius about the approach line that must be free of the part in front of the handle."""
MAX_PINCH_WIDTH_M = 0.06
"""The Panda's fingers open 8 cm; a handle must be narrower than this across its short side."""
PART_SAMPLES = 16384
FINGER_DEPTH_M = 0.015
"""The TCP sits this far below the protrusion's outer surface, so the finger pads wrap it."""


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
    """`handle`, `edge` or `button`: how the grasp was found."""


def ground_truth_kinematics(env) -> KinematicModel:
    """The target joint from the simulator, in the world frame (`env` is an `AOTEnv`)."""
    spec = env.joint_spec_world()
    lower, upper = spec["joint_limits"]
    joint_type = "revolute" if spec["joint_type"][0] > 0.5 else "prismatic"
    return KinematicModel(joint_type, spec["joint_axis"], spec["joint_pivot"], float(upper - lower))


def part_points_world(env, n: int = PART_SAMPLES) -> np.ndarray:
    """(n, 3) points sampled on the moving part's visual mesh, in the world frame, at the current state."""
    import trimesh

    mesh = env.part_mesh(visual=True)
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
    m = env.target_link.pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
    return np.asarray(pts, np.float64) @ m[:3, :3].T + m[:3, 3]


def object_points_world(env, n: int = PART_SAMPLES) -> np.ndarray:
    """(n, 3) points on the object's links other than the moving part, world, current state."""
    import trimesh
    from mani_skill.utils.geometry.trimesh_utils import get_render_shape_meshes, merge_meshes

    meshes = []
    for link in env.object.links:
        if link is env.target_link or link.name == env.target_link.name:
            continue
        comp = link._objs[0].entity.find_component_by_type(__import__("sapien").render.RenderBodyComponent)
        if comp is None:
            continue
        mesh = merge_meshes([m for shape in comp.render_shapes for m in get_render_shape_meshes(shape)])
        if mesh is not None:
            mesh.apply_transform(link.pose.to_transformation_matrix()[0].cpu().numpy())
            meshes.append(mesh)
    if not meshes:
        return np.zeros((0, 3))
    pts, _ = trimesh.sample.sample_surface(merge_meshes(meshes), n, seed=0)
    return np.asarray(pts, np.float64)


def _frame(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Rotation with z = approach and y = closing (orthogonalized): (3, 3)."""
    z = approach / np.linalg.norm(approach)
    y = closing - (closing @ z) * z
    if np.linalg.norm(y) < 1e-6:
        y = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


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


FRONT_ALIGNMENT = 0.7
"""If the opening direction at the part's centre is within acos(this) of the part's front, protrusions
are sought along the opening direction (doors, drawers); otherwise along the front (levers, toggles, lids)."""


def _handle_along(points: np.ndarray, kin: KinematicModel, outward: np.ndarray,
                  obstacles: np.ndarray | None = None) -> GroundedGrasp | None:
    """A pinch on what protrudes most along `outward`, if it is a handle: narrower than the part
    (`HANDLE_MAX_FRACTION`) and than the fingers can span (`MAX_PINCH_WIDTH_M`). For revolute parts
    the part's outer rim (most leverage, where handles sit) is searched after the whole part."""
    regions = [points]
    if kin.joint_type == "revolute":
        r = np.linalg.norm(np.cross(kin.axis, points - kin.pivot), axis=1)
        regions.append(points[r >= np.quantile(r, 0.75)])
    _, _, part_ext = _in_plane_axes(points, outward)
    blockers = points if obstacles is None else np.concatenate([points, obstacles])
    h_all = blockers @ outward
    for region in regions:
        h = region @ outward
        top = region[h >= h.max() - PROTRUSION_DEPTH_M]
        if len(top) < 4:
            continue
        _, short_axis, top_ext = _in_plane_axes(top, outward)
        narrow = top_ext[0] < HANDLE_MAX_FRACTION * part_ext.max() or top_ext[1] < HANDLE_MAX_FRACTION * part_ext.min()
        center = top.mean(0)
        # The fingers come in along -outward: nothing of the part may stand in front of the handle.
        off_line = blockers - center - np.outer(h_all - center @ outward, outward)
        near = np.linalg.norm(off_line, axis=1) < APPROACH_CLEARANCE_M
        clear = not near.any() or h_all[near].max() <= center @ outward + PROTRUSION_DEPTH_M
        if narrow and top_ext[1] < MAX_PINCH_WIDTH_M and clear:
            grasp = np.eye(4)
            grasp[:3, :3] = _frame(-outward, short_axis)
            grasp[:3, 3] = top.mean(0) - outward * FINGER_DEPTH_M
            return GroundedGrasp(grasp, "grasp", top, "handle")
    return None


def ground_grasp(points: np.ndarray, kin: KinematicModel, front: np.ndarray | None = None,
                 obstacles: np.ndarray | None = None) -> GroundedGrasp:
    """A grasp on the part from its surface points (M, 3), its joint and the horizontal direction
    its object faces (`AOTEnv.front`; see the module docstring). `obstacles` (K, 3): points of the
    rest of the object, which must not stand in front of a handle.

    Handles are sought along the opening direction and along the front: first along the opening
    direction where it is close to the front (doors, drawers) or for prismatic parts (a lid's knob),
    else along the front first (levers, toggles, sliding sashes).
    """
    centroid = points.mean(0)
    force = kin.force_direction(centroid)
    if np.linalg.norm(force) < 1e-6:
        raise ValueError("the part's centroid lies on its revolute axis; no opening direction to grasp along")
    if kin.joint_type == "prismatic" and kin.travel < PRESS_TRAVEL_M:
        # A button moves along its axis as it opens, so its exposed face is the one at the back
        # of the motion: press that face along the axis.
        h = points @ force
        face = points[h <= h.min() + PROTRUSION_DEPTH_M]
        grasp = np.eye(4)
        grasp[:3, :3] = _frame(force, _in_plane_axes(points, force)[1])
        grasp[:3, 3] = face.mean(0)
        return GroundedGrasp(grasp, "press", face, "button")
    directions = [force]
    if front is not None and force @ front < FRONT_ALIGNMENT:
        front = np.asarray(front, np.float64)
        directions = [force, front] if kin.joint_type == "prismatic" else [front, force]
    if kin.joint_type == "revolute":
        # Levers and knobs: pinched from along their axis, from the side facing up (or the front).
        side = np.array([0.0, 0.0, 1.0]) if abs(kin.axis[2]) > 0.5 else (front if front is not None else force)
        directions.append(kin.axis if kin.axis @ side >= 0 else -kin.axis)
    for outward in directions:
        grasp = _handle_along(points, kin, outward, obstacles)
        if grasp is not None:
            return grasp
    return _edge_grasp(points, kin, directions[0])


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
    grasp = np.eye(4)
    grasp[:3, :3] = _frame(-radial, outward)
    grasp[:3, 3] = center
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
        self.grounded = ground_grasp(part_points_world(base), kin, base.front, object_points_world(base))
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
    grounded = ground_grasp(part_points_world(env), kin, env.front, object_points_world(env))
    # A region too small to fit (a sliver of an edge) is replaced by the whole part.
    region = grounded.region if len(grounded.region) >= 8 else part_points_world(env)
    fit = fit_geometric_aot(region)
    env.aot_gt_fit = fit
    spec = env.joint_spec_world()
    vec = encode_aot(aot_vector_layout(), fit["template"], fit["params"], fit["pose"], kin.joint_type,
                     spec["joint_axis"], spec["joint_pivot"], spec["joint_limits"])
    cache[env.instance.key] = (vec, fit)
    return vec
