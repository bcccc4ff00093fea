"""AOTNet's policy: perceive the AOTs from the goal clouds, ground the affordances, interact.

At reset, from the observation alone (no simulator state):

1. **Perception** (`perceive.perceive`): the moving part is segmented from the two clouds, with
   the camera position for visibility reasoning; the kinematic AOT is the network's estimate refined
   by the joint fit (`joint_fit.py`: revolute and prismatic fitted to the part's two placements, the
   better kept); the geometric AOT of the part comes from the geometric network.
2. **Grounding** (`choose_grasp`): the grasp candidates are the geometric AOT's closed-form grasps
   plus a grasp grounded on the segmented part's points (`agents.oracle.ground_grasp`, the same
   rule the oracle applies to ground truth). A candidate must lie on the observed part and approach
   from the front; among those the one farthest from a revolute axis wins (most leverage).
   The front is the horizontal direction from the part to the gripper's start pose: the suite
   starts the gripper in front of the target part, and the agent knows its own pose.
3. **Interaction**: the shared `InteractionController`, which re-grounds the force direction every
   step from the estimated axis and the gripper's position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from agents.aotnet.joint_fit import FIT_STEPS
from agents.aotnet.perceive import AOTNetModels, Perception, load_default_model, perceive
from agents.aotnet.segment import local_spacing, self_knn
from agents.controller import ACTION_DIM, InteractionController, KinematicModel
from agents.oracle import OBJECT_MAX_SAMPLES, OBJECT_SPACING_M, GroundedGrasp, drop_repeats, ground_grasps

MIN_TRAVEL = {"revolute": 0.2, "prismatic": 0.02}
"""Floor on the estimated travel (rad, m), so a badly estimated range still moves the part."""
ON_PART_M = 0.02
"""A grasp must lie within this of an observed point of the moving part."""


def _front(tcp_position: np.ndarray, part_centre: np.ndarray) -> np.ndarray:
    d = np.asarray(tcp_position, np.float64) - part_centre
    d[2] = 0.0
    n = np.linalg.norm(d)
    return d / n if n > 1e-6 else np.array([-1.0, 0.0, 0.0])


DENSIFY_NEIGHBOURS = 8
"""Neighbours that give each camera point its local spacing and surface normal (`densify_surface`)."""


def densify_surface(points: np.ndarray, spacing: float = OBJECT_SPACING_M, max_points: int = OBJECT_MAX_SAMPLES
                    ) -> np.ndarray:
    """Points (K, 3) of a camera cloud's surface resampled about `spacing` m apart: each point is
    replaced by a square grid on its local tangent plane, as wide as its local spacing (the distance
    to its 4th nearest neighbour). (K', 3).

    Why: the grasp checks count obstacle points inside the gripper's boxes against
    `COLLISION_TOLERANCE` points, set for the oracle's samples `OBJECT_SPACING_M` apart. A camera
    cloud of a 1 m object is 2-3 cm apart, so a finger can pass through a panel between its points
    and count as free (a table door's grasp from above, through the table top)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) <= DENSIFY_NEIGHBOURS:
        return points
    dist, index = self_knn(torch.from_numpy(points), DENSIFY_NEIGHBOURS + 1)  # (K, k+1), each point first
    local, index = local_spacing(dist).numpy(), index.numpy()  # (K,) the 4th nearest other point
    nbrs = points[index] - points[index].mean(1, keepdims=True)  # (K, k+1, 3)
    normal = np.linalg.eigh(np.einsum("kni,knj->kij", nbrs, nbrs))[1][:, :, 0]  # (K, 3) least-spread direction
    helper = np.where(np.abs(normal[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    t1 = np.cross(normal, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    per_side = np.clip(np.ceil(local / spacing), 1, None).astype(int)  # (K,)
    budget = np.sqrt(max_points / np.square(per_side).sum())
    if budget < 1:  # too many: coarser grids everywhere
        per_side = np.maximum(1, (per_side * budget).astype(int))
    out = [points[per_side == 1]]
    for m in np.unique(per_side[per_side > 1]):
        sel = per_side == m
        u = (np.arange(m) + 0.5) / m - 0.5  # (m,) grid offsets in units of the local spacing
        uu, vv = [g.ravel() for g in np.meshgrid(u, u)]
        step = local[sel, None, None]
        grid = points[sel, None] + step * (uu[None, :, None] * t1[sel, None] + vv[None, :, None] * t2[sel, None])
        out.append(grid.reshape(-1, 3))
    return np.concatenate(out)


def geometric_grasps(p: Perception) -> np.ndarray:
    """The geometric AOT's grasps in the world: (K, 4, 4); empty without a geometric estimate."""
    if p.geometric is None:
        return np.zeros((0, 4, 4))
    import aot_core

    t = aot_core.get(p.geometric.template)
    with torch.no_grad():
        g = t.grasps(geometric_params(p), pose=p.geometric.pose[None].float())[0]
    return g.numpy().astype(np.float64)


def geometric_params(p: Perception) -> torch.Tensor:
    """The geometric AOT's parameters (1, n), clamped into the template's ranges, so that the
    template's own range checks accept them whatever the estimate."""
    import aot_core

    t = aot_core.get(p.geometric.template)
    return p.geometric.params[None].float().clamp(t.param_low, t.param_high)


def choose_grasp(candidates: np.ndarray, fallback: GroundedGrasp, part: np.ndarray, kin: KinematicModel,
                 front: np.ndarray) -> tuple[np.ndarray, str]:
    """The grasp pose (4, 4) to use and where it came from (`aot` or `cloud`).

    Candidates (K, 4, 4) count if they lie on the observed part (within `ON_PART_M`) and approach
    from the front (their +z, the approach, points against `front`); the fallback is the grasp
    grounded on the part's points.
    """
    pool = [(fallback.grasp, "cloud")]
    for g in candidates:
        near = np.linalg.norm(part - g[:3, 3], axis=1).min() if len(part) else np.inf
        if near <= ON_PART_M and g[:3, 2] @ front < 0:
            pool.append((g, "aot"))

    # The cloud-grounded grasp wins ties: it was built to be reachable from the part's own surface.
    best = max(pool, key=lambda c: (kin.radius(c[0][:3, 3]), c[1] == "cloud"))
    return best


@dataclass
class AOTNetAgent:
    """The `aotnet` policy of the evaluator (the `Agent` protocol): `reset(obs, info)`, `act(obs, info)`."""

    fit_steps: int = FIT_STEPS
    """Adam steps of the joint fit (`joint_fit.fit_joint`)."""
    model: AOTNetModels | None = None
    """The networks; None: the shipped weights (`load_default_model`)."""

    def __post_init__(self):
        self.model = self.model if self.model is not None else load_default_model()
        self.controller: InteractionController | None = None
        self.diagnostics: dict = {}
        self._blind = False

    def reset(self, obs: dict, info: dict, env=None) -> None:
        self._blind = bool((np.asarray(obs.get("cloud_valid", [1.0, 1.0])) < 0.5).any())
        if self._blind:
            # The camera saw nothing of the object (the clouds are zeros): nothing to perceive or
            # grasp, so the hand holds still and the episode fails, instead of the reset raising.
            self.controller, self.perception, self.kinematics = None, None, None
            self.diagnostics = {"no_goal_cloud": True}
            return
        initial = np.asarray(obs["cloud_initial"], np.float64)
        final = np.asarray(obs["cloud_final"], np.float64)
        eye = obs.get("camera_eye")
        p = perceive(torch.as_tensor(initial, dtype=torch.float32), torch.as_tensor(final, dtype=torch.float32),
                     self.model, eye=None if eye is None else torch.as_tensor(eye, dtype=torch.float32),
                     fit_steps=self.fit_steps)
        mask0 = p.moving_mask.numpy()
        if mask0.sum() < 4:  # nothing found: ground on the whole object
            mask0 = np.ones(len(initial), bool)
        part0, static = initial[mask0], initial[~mask0]
        k = p.kinematic
        kin = KinematicModel(k.template, k.axis.numpy().astype(np.float64),
                             k.pivot.numpy().astype(np.float64) if k.pivot is not None else part0.mean(0),
                             max(float(k.range_estimate), MIN_TRAVEL[k.template]))
        front = _front(obs["tcp_pose"][:3], part0.mean(0))
        # Both surfaces resampled to the oracle's density for the free-space checks: between the
        # part's own camera points a finger could pass through its face (`densify_surface`).
        ranked = ground_grasps(part0, kin, front, densify_surface(static) if len(static) else None,
                               part_surface=densify_surface(part0))
        grounded = ranked[0]
        grasp, source = choose_grasp(geometric_grasps(p), grounded, part0, kin, front)
        mode = grounded.mode if source == "cloud" else "grasp"
        # The cloud's other grasps are the fallbacks when this one fails before moving the part.
        chosen = GroundedGrasp(grasp, mode, part0, "chosen")
        fallbacks = [(g.grasp, g.mode) for g in drop_repeats([chosen, *ranked])[1:]]
        self.controller = InteractionController(grasp, kin, mode=mode, fallbacks=fallbacks)
        self.perception, self.kinematics = p, kin
        self.diagnostics = {
            "estimated_joint_type": kin.joint_type,
            "estimated_axis": kin.axis.tolist(),
            "estimated_pivot": kin.pivot.tolist(),
            "estimated_travel": kin.travel,
            "network_joint_type": p.network_kinematic.template if p.network_kinematic else None,
            "fit_cost_m": p.fit_cost_m,
            "geometric_template": p.geometric.template if p.geometric else None,
            "grasp_source": source,
            "grasp_position": grasp[:3, 3].tolist(),
            "grasp_kind": grounded.kind if source == "cloud" else "aot",
            "moving_points": p.num_moving_points,
            "low_confidence": p.low_confidence,
            "perception_s": round(p.latency_s, 3),
        }

    def act(self, obs: dict, info: dict | None = None) -> np.ndarray:
        if self._blind:  # a zero action: the hand holds still
            return np.zeros(ACTION_DIM, np.float32)
        if self.controller is None:
            raise RuntimeError("AOTNetAgent.act before reset")
        return self.controller.act(obs)

    def episode_metrics(self) -> dict:
        c = self.controller
        return self.diagnostics | ({"regrasps": c.regrasps, "fallbacks_used": c.fallbacks_used} if c else {})
