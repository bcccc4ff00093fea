"""AOTNet's perception pipeline: from a task's initial and final clouds to AOT instances in the world.

    from agents.aotnet.perceive import load_default_model, perceive
    model = load_default_model()                # shipped weights in agents/aotnet/weights/
    p = perceive(initial, final, model)         # (N, 3), (M, 3) world-frame float tensors
    p.kinematic.template, p.kinematic.axis, p.geometric.pose, p.low_confidence, p.latency_s

Steps: (1) segment the moving part by comparing the clouds, with visibility reasoning when the
camera position is known (`segment.py`); (2) the kinematic net on the part's initial and final
placements; (3) the joint fit (`joint_fit.py`): both kinematic templates fitted to the part's two
placements, starting from the network's estimate and from geometric guesses, the better one kept;
(4) the geometric net on the part's initial placement (optionally refined by gradient descent on the
Point2Mesh loss, `refine.py`); (5) everything in the world frame.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import torch
from torch import Tensor

from agents.aotnet.data import KINEMATIC_NAMES
from agents.aotnet.encoder import subsample
from agents.aotnet.model import GeometricNet, KinematicNet, load_network
from agents.aotnet.joint_fit import FIT_STEPS, JointFit, fit_joint, land_motion
from agents.aotnet.refine import refine
from agents.aotnet.segment import nearest_distance, segment_moving

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
"""Shipped weights: `kinematic.pt` and `geometric.pt` (+ a JSON each saying how they were made)."""
MIN_MOVING_POINTS = 50
"""Below this many moving points (in either placement) the result is flagged low-confidence."""
MIN_TYPE_CONFIDENCE = 0.6
"""Below this joint-type probability the result is flagged low-confidence."""
NET_POINTS = 2048
"""Each segmented placement is resampled to this many points before the networks."""
PERCEPTION_THREADS = 1
"""torch intra-op threads during `perceive` (restored after): batch-1 inference on small clouds gains
little from more, and on a shared 2-core machine 2 threads measured 20x slower (docs/aotnet.md).
Independent stages still run side by side, one intra-op thread each (`parallel.both`)."""
MEMO_SIZE = 8
"""Perceptions `perceive` remembers (least recently used dropped first). Perception is a deterministic
function of its inputs, and the evaluator runs several policies that read it (aotnet, sac/aot,
tqc/aot) on the same episode in one worker: they share one computation instead of three."""


@dataclass
class KinematicAOT:
    template: str
    """`revolute` or `prismatic`."""
    confidence: float
    """Network: softmax probability of `template`. Fit: the cost margin, other / (chosen + other)
    (0.5 when both templates explain the motion equally, 1 when only the chosen one does)."""
    axis: Tensor
    """(3,) unit vector: rotation axis (revolute) or translation direction (prismatic), world frame."""
    pivot: Tensor | None
    """(3,) a point on the revolute axis, world frame; None for prismatic."""
    range_estimate: float
    """Estimated motion from the initial to the final state: radians (revolute) or metres (prismatic)."""


@dataclass
class GeometricAOT:
    template: str
    """Name of the geometric AOT in `aot_core`."""
    confidence: float
    """Softmax probability of `template`."""
    params: Tensor
    """(num_params,) the template's parameters."""
    pose: Tensor
    """(4, 4) template -> world."""
    refined: bool = False
    """Whether test-time refinement adjusted params and pose."""


@dataclass
class Perception:
    kinematic: KinematicAOT
    """The joint fit's estimate (the network's when `fit_steps=0`)."""
    geometric: GeometricAOT | None
    """None when no geometric network is loaded."""
    num_moving_points: int
    """Moving points found by segmentation (the smaller of the two placements)."""
    low_confidence: bool
    """True when the result should not be trusted; `reasons` says why."""
    reasons: list[str] = field(default_factory=list)
    latency_s: float = 0.0
    """Wall time of `perceive` (segmentation + networks [+ refinement])."""
    moving_mask: Tensor | None = None
    """(N,) bool: the initial-cloud points segmented as the moving part."""
    final_moving_mask: Tensor | None = None
    """(M,) bool: the final-cloud points segmented as the moving part."""
    network_kinematic: KinematicAOT | None = None
    """The kinematic net's own estimate (the start of the joint fit)."""
    fit_cost_m: dict[str, float] = field(default_factory=dict)
    """Each template's joint-fit cost (trimmed Chamfer plus `JointFit.view_cost`, m), which chose the
    template; empty without the fit."""


@dataclass
class AOTNetModels:
    kinematic: KinematicNet
    geometric: GeometricNet | None


@lru_cache(maxsize=4)
def load_default_model(weights_dir: Path = WEIGHTS_DIR, require_geometric: bool = False) -> AOTNetModels:
    """Load (once) the shipped weights from `weights_dir`.

    The kinematic net is required. The geometric net is optional unless `require_geometric`:
    when its file is missing or was trained on another template set than the installed `aot_core`,
    `geometric` is None and `perceive` flags its results (kinematics alone still ground a motion).
    """
    kinematic = load_network(Path(weights_dir) / "kinematic.pt")
    try:
        geometric = load_network(Path(weights_dir) / "geometric.pt")
    except (FileNotFoundError, ValueError):
        if require_geometric:
            raise
        geometric = None
    return AOTNetModels(kinematic, geometric)


def check_cloud(cloud: Tensor, name: str) -> Tensor:
    """Validate one (N, 3) cloud; a clear ValueError otherwise."""
    if not isinstance(cloud, Tensor):
        cloud = torch.as_tensor(cloud)
    if cloud.ndim != 2 or cloud.shape[-1] != 3:
        raise ValueError(f"{name} cloud must have shape (N, 3), got {tuple(cloud.shape)}")
    if cloud.shape[0] == 0:
        raise ValueError(f"{name} cloud is empty: render the target object (is the camera pointed at it?)")
    if not torch.isfinite(cloud).all():
        raise ValueError(f"{name} cloud has NaN or inf points: drop invalid depth pixels before perception")
    return cloud.detach().float().cpu().clone()  # a copy: also a normal tensor if given an inference-mode one


@torch.no_grad()
def network_joints(net: KinematicNet, part0: Tensor, part1: Tensor) -> dict[str, KinematicAOT]:
    """The kinematic net's estimate of each template on the part's placements part0 (N, 3), part1
    (M, 3): its classifier's probability of it, and the joint solved from its matches where it has
    a correspondence head (`matched_*`), else its estimator's."""
    out = net(subsample(part0[None], NET_POINTS), subsample(part1[None], NET_POINTS), side_by_side=True)
    prob = out["logits"].softmax(-1)[0]
    p = "matched_" if "matched_axis" in out else ""
    return {"revolute": KinematicAOT("revolute", float(prob[0]), out[p + "axis"][0], out[p + "pivot"][0],
                                     float(out[p + "amount"][0, 0])),
            "prismatic": KinematicAOT("prismatic", float(prob[1]), out[p + "direction"][0], None,
                                      float(out[p + "amount"][0, 1]))}


def preferred(joints: dict[str, KinematicAOT]) -> KinematicAOT:
    """Of `network_joints`' estimates, the template the classifier prefers (a tie goes to revolute)."""
    return max(joints.values(), key=lambda k: k.confidence)


def _kinematics(net: KinematicNet, part0: Tensor, part1: Tensor) -> KinematicAOT:
    """The net's estimate of the template its classifier prefers (the joint fit's start for that
    template). Starting the fit from a correspondence net's estimate of both templates, or of the
    preferred one, each lost joint types on the dumped env clouds (docs/aotnet.md, "Shipped weights")."""
    return preferred(network_joints(net, part0, part1))


def _geometry(net: GeometricNet, part: Tensor, refine_steps: int) -> GeometricAOT:
    with torch.no_grad():
        out = net(subsample(part[None], NET_POINTS))
    prob = out["logits"].softmax(-1)[0]
    t = int(prob.argmax())
    name = net.names[t]
    k = net.heads.num_params[t]
    params, pose = out["params"][0, t, :k], out["pose"][0, t]
    if refine_steps > 0:
        params, pose = refine(name, params, pose, part, steps=refine_steps)
    return GeometricAOT(name, float(prob[t]), params, pose, refined=refine_steps > 0)


@contextmanager
def _threads(n: int | None):
    before = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def perceive(initial: Tensor, final: Tensor, model: AOTNetModels | None = None, eye: Tensor | None = None,
             refine_steps: int = 0, fit_steps: int = FIT_STEPS, threads: int | None = PERCEPTION_THREADS,
             memo: bool = True) -> Perception:
    """AOT instances of the part that moves between `initial` (N, 3) and `final` (M, 3) (world frame).

    eye (3,): the camera position (the env's `camera_eye`), for visibility-aware segmentation; without
    it, surfaces the part hides or reveals are mistaken for the part. `fit_steps` > 0 runs the joint
    fit (`joint_fit.py`) from the network's estimate; 0 keeps the network's estimate.
    Raises ValueError on an empty, NaN or misshapen cloud. With fewer than MIN_MOVING_POINTS moving
    points it still answers (on whatever it found, or the whole clouds if nothing moved), flagged
    `low_confidence`. `refine_steps` > 0 turns on test-time refinement of the geometric AOT
    (`refine.py`). `threads`: torch threads while perceiving (None: leave as is). `memo`: answer a
    repeated call with the same (shared, not to be mutated) result (`MEMO_SIZE`); its `latency_s` is
    that of the computation. Timing loops pass False.
    """
    model = model if model is not None else load_default_model()
    key = _memo_key(initial, final, eye, model, refine_steps, fit_steps) if memo else None
    if key is not None and key in _MEMO:
        _MEMO.move_to_end(key)
        return _MEMO[key][1]
    # The joint fit and refinement descend with autograd, which torch.inference_mode (an evaluation
    # loop's) forbids; nothing perception returns carries a graph.
    with torch.inference_mode(False), _threads(threads):
        p = _perceive(initial, final, model, eye, refine_steps, fit_steps)
    if key is not None:
        _MEMO[key] = (model, p)  # holding the model keeps its id (in the key) from being reused
        while len(_MEMO) > MEMO_SIZE:
            _MEMO.popitem(last=False)
    return p


_MEMO: OrderedDict[tuple, tuple[AOTNetModels, Perception]] = OrderedDict()


def _memo_key(initial, final, eye, model: AOTNetModels, refine_steps: int, fit_steps: int) -> tuple | None:
    """A digest of everything `_perceive` depends on; None (no memo) for inputs it will reject."""
    try:
        arrays = [torch.as_tensor(x).detach().float().cpu().contiguous().numpy() for x in (initial, final)]
    except (TypeError, ValueError, RuntimeError):
        return None
    if eye is not None:
        arrays.append(torch.as_tensor(eye, dtype=torch.float32).reshape(-1).numpy())
    digest = hashlib.blake2b(digest_size=16)
    for a in arrays:
        digest.update(repr(a.shape).encode())
        digest.update(a.tobytes())
    return digest.hexdigest(), eye is None, id(model), refine_steps, fit_steps


def _fitted(net: KinematicAOT, part0: Tensor, part1: Tensor, initial: Tensor, spacing0: Tensor, steps: int,
            eye: Tensor | None, final: Tensor) -> tuple[KinematicAOT, dict, JointFit]:
    """The joint fit started from the network's estimate: (kinematic AOT, cost per template, the fit).
    The amount of a backward or prismatic fit is then re-chosen by where the part's final points
    land (`land_motion`; spacing0 (N,) m: the initial points' local spacing; final (M, 3): the whole
    final cloud, for the view cost ahead, `fit_joint`)."""
    guess = (net.axis, net.pivot, net.range_estimate)
    best, fits = fit_joint(part0, part1, initial, {net.template: guess}, steps, eye=eye, cloud1=final)
    if best.backward or best.kind == "prismatic":
        best = land_motion(best, part1, initial, spacing0)
    other = fits["prismatic" if best.kind == "revolute" else "revolute"]
    margin = other.decision_cost / max(best.decision_cost + other.decision_cost, 1e-12)
    kin = KinematicAOT(best.kind, margin, best.axis, best.pivot, best.amount)
    return kin, {k: f.decision_cost for k, f in fits.items()}, best


def recover_initial_part(initial: Tensor, final: Tensor, mask0: Tensor, mask1: Tensor, changed0: Tensor,
                         fit: JointFit, spacing: Tensor, radius: float) -> Tensor:
    """(N,) bool: the part's initial points, completed with the fitted joint.

    Visibility reasoning leaves out the part's initial points that its own final placement hides
    (a drawer's front, a door handle the opened door covers). Added back: initial points that the
    part's final points (mask1), moved back by the joint, land on (within the initial point's local
    spacing (N,) m, `Segmentation.spacing_initial`); and changed initial points that the joint moves
    onto the final cloud (within the changed test's radius, m: these are changed points already, so
    the static rim around the part is not among them). Landing within the radius (3 spacings) took
    in that rim, where grasps then landed (procedural env section: grasp on the part 0.906 -> 0.953,
    the part's IoU 0.80 -> 0.86; landing `onto` within the spacing too: 0.941 and 0.85).
    """
    landed = nearest_distance(initial, fit.move(final[mask1], -fit.amount)) < spacing
    hidden = changed0 & ~mask0
    if hidden.any():
        onto = torch.zeros_like(hidden)
        onto[hidden] = nearest_distance(fit.move(initial[hidden]), final) < radius
        landed = landed | onto
    return mask0 | landed


def _perceive(initial: Tensor, final: Tensor, model: AOTNetModels | None, eye: Tensor | None, refine_steps: int,
              fit_steps: int) -> Perception:
    start = time.perf_counter()
    initial, final = check_cloud(initial, "initial"), check_cloud(final, "final")
    if eye is not None:
        eye = torch.as_tensor(eye, dtype=torch.float32).reshape(3).clone()
    seg = segment_moving(initial, final, eye)
    reasons = []
    mask0, mask1 = seg.initial_mask, seg.final_mask
    if seg.num_moving < MIN_MOVING_POINTS:
        reasons.append(f"only {seg.num_moving} moving points (< {MIN_MOVING_POINTS}): the part barely "
                       f"moved or is hidden from the camera")
        if mask1.sum() == 0 or mask0.sum() + mask1.sum() < 8:  # nothing to fit: use the whole clouds
            mask0, mask1 = torch.ones_like(mask0), torch.ones_like(mask1)
    part0, part1 = initial[mask0], final[mask1]
    net_kin = _kinematics(model.kinematic, part0 if len(part0) else part1, part1)
    kin, costs = net_kin, {}
    if fit_steps > 0:
        kin, costs, fit = _fitted(net_kin, part0, part1, initial, seg.spacing_initial, fit_steps, eye, final)
        mask0 = recover_initial_part(initial, final, mask0, mask1, seg.changed_initial, fit, seg.spacing_initial, seg.radius)
        part0 = initial[mask0]
    if kin.confidence < MIN_TYPE_CONFIDENCE:
        reasons.append(f"joint type {kin.template} has confidence {kin.confidence:.2f} < {MIN_TYPE_CONFIDENCE}")
    geo = None
    if model.geometric is not None:
        geo = _geometry(model.geometric, part0 if len(part0) else part1, refine_steps)
    else:
        reasons.append("no geometric network loaded (see agents/aotnet/weights/)")
    return Perception(kin, geo, seg.num_moving, bool(reasons), reasons, time.perf_counter() - start,
                      mask0, mask1, net_kin, costs)


__all__ = ["perceive", "load_default_model", "network_joints", "preferred", "Perception", "KinematicAOT",
           "GeometricAOT", "AOTNetModels", "KINEMATIC_NAMES", "WEIGHTS_DIR"]
