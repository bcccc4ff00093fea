"""AOTNet's policy: perceive the AOTs from the goal clouds, ground the affordances, interact.

At reset, from the observation alone (no simulator state):

1. **Perception** (`perceive.perceive`): the moving part is segmented from the two clouds, the
   kinematic AOT and the geometric AOT of the part are estimated by the networks.
2. **Joint fit** (`fit_joint`): both kinematic templates, revolute and prismatic, are fitted to the
   part's two placements by `refine.fit_joint_motion` (directed Chamfer from the moved initial
   points to the final points), starting from the network's estimate and from geometric guesses; the prismatic
   model is kept unless the revolute one fits clearly better (`REVOLUTE_GAIN`), since a revolute
   joint of large radius can mimic any small translation.
3. **Grounding** (`choose_grasp`): the grasp candidates are the geometric AOT's closed-form grasps
   plus a grasp grounded on the segmented part's points (`agents.oracle.ground_grasp`, the same
   rule the oracle applies to ground truth). A candidate must lie on the observed part and approach
   from the front; among those the one farthest from a revolute axis wins (most leverage).
   The front is the horizontal direction from the part to the gripper's start pose: the suite
   starts the gripper in front of the target part, and the agent knows its own pose.
4. **Interaction**: the shared `InteractionController`, which re-grounds the force direction every
   step from the estimated axis and the gripper's position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from agents.aotnet.perceive import Perception, load_default_model, perceive
from agents.aotnet.refine import fit_joint_motion
from agents.controller import InteractionController, KinematicModel
from agents.oracle import GroundedGrasp, ground_grasp

REVOLUTE_GAIN = 0.7
"""The revolute fit is kept only if its Chamfer is below this fraction of the prismatic fit's."""
MIN_TRAVEL = {"revolute": 0.2, "prismatic": 0.02}
"""Floor on the estimated travel (rad, m), so a badly estimated range still moves the part."""
ON_PART_M = 0.02
"""A grasp must lie within this of an observed point of the moving part."""


def fit_joint(p: Perception, part0: np.ndarray, part1: np.ndarray, steps: int = 60) -> tuple[KinematicModel, dict]:
    """The kinematic model that best moves part0 (N, 3) onto part1 (M, 3); see the module docstring.

    Returns the model (positive travel opens) and diagnostics: each template's Chamfer residual (m).
    """
    t0, t1 = torch.as_tensor(part0, dtype=torch.float32), torch.as_tensor(part1, dtype=torch.float32)
    net = p.kinematic
    fits, residual = {}, {}
    for kind in ("revolute", "prismatic"):
        same = net.template == kind
        axis0 = net.axis if same else torch.as_tensor(part1.mean(0) - part0.mean(0) + 1e-6, dtype=torch.float32)
        axis0 = axis0 / axis0.norm().clamp_min(1e-9)
        pivot0 = net.pivot if (same and net.pivot is not None) else t0.mean(0)
        amount0 = net.range_estimate if same else float(np.linalg.norm(part1.mean(0) - part0.mean(0)))
        axis, pivot, amount, residual[kind] = fit_joint_motion(
            kind, axis0, pivot0 if kind == "revolute" else None, amount0, t0, t1, steps=steps)
        axis = axis.detach().numpy().astype(np.float64)
        if amount < 0:  # positive motion must open
            axis, amount = -axis, -amount
        pivot = pivot.detach().numpy() if pivot is not None else part0.mean(0)
        fits[kind] = KinematicModel(kind, axis, pivot, max(float(amount), MIN_TRAVEL[kind]))
    kind = "revolute" if residual["revolute"] < REVOLUTE_GAIN * residual["prismatic"] else "prismatic"
    return fits[kind], {"fit_residual_m": residual, "network_joint_type": net.template}


def _front(tcp_position: np.ndarray, part_centre: np.ndarray) -> np.ndarray:
    d = np.asarray(tcp_position, np.float64) - part_centre
    d[2] = 0.0
    n = np.linalg.norm(d)
    return d / n if n > 1e-6 else np.array([-1.0, 0.0, 0.0])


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

    def leverage(g: np.ndarray) -> float:
        if kin.joint_type == "prismatic":
            return 0.0
        return float(np.linalg.norm(np.cross(kin.axis, g[:3, 3] - kin.pivot)))

    # The cloud-grounded grasp wins ties: it was built to be reachable from the part's own surface.
    best = max(pool, key=lambda c: (leverage(c[0]), c[1] == "cloud"))
    return best


@dataclass
class AOTNetAgent:
    """The `aotnet` policy of the evaluator (the `Agent` protocol): `reset(obs, info)`, `act(obs, info)`."""

    fit_steps: int = 60
    """Adam steps of the joint fit (`refine.fit_joint_motion`)."""

    def __post_init__(self):
        self.model = load_default_model()
        self.controller: InteractionController | None = None
        self.diagnostics: dict = {}

    def reset(self, obs: dict, info: dict, env=None) -> None:
        initial = np.asarray(obs["cloud_initial"], np.float64)
        final = np.asarray(obs["cloud_final"], np.float64)
        t_initial, t_final = torch.as_tensor(initial, dtype=torch.float32), torch.as_tensor(final, dtype=torch.float32)
        p = perceive(t_initial, t_final, self.model)
        mask0, mask1 = p.moving_mask.numpy(), p.final_moving_mask.numpy()
        if mask0.sum() < 4 or mask1.sum() < 4:  # nothing moved visibly: fall back to the whole clouds
            mask0, mask1 = np.ones(len(initial), bool), np.ones(len(final), bool)
        part0, part1, static = initial[mask0], final[mask1], initial[~mask0]
        kin, fit = fit_joint(p, part0, part1, steps=self.fit_steps)
        front = _front(obs["tcp_pose"][:3], part0.mean(0))
        grounded = ground_grasp(part0, kin, front, static if len(static) else None)
        grasp, source = choose_grasp(geometric_grasps(p), grounded, part0, kin, front)
        mode = grounded.mode if source == "cloud" else "grasp"
        self.controller = InteractionController(grasp, kin, mode=mode)
        self.perception, self.kinematics = p, kin
        self.diagnostics = {
            "estimated_joint_type": kin.joint_type,
            "estimated_axis": kin.axis.tolist(),
            "estimated_pivot": kin.pivot.tolist(),
            "estimated_travel": kin.travel,
            "geometric_template": p.geometric.template if p.geometric else None,
            "grasp_source": source,
            "grasp_position": grasp[:3, 3].tolist(),
            "grasp_kind": grounded.kind if source == "cloud" else "aot",
            "moving_points": p.num_moving_points,
            "low_confidence": p.low_confidence,
            "perception_s": round(p.latency_s, 3),
        } | fit

    def act(self, obs: dict, info: dict | None = None) -> np.ndarray:
        if self.controller is None:
            raise RuntimeError("AOTNetAgent.act before reset")
        return self.controller.act(obs)

    def episode_metrics(self) -> dict:
        return dict(self.diagnostics)
