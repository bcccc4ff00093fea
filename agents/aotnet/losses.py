"""AOTNet's training losses.

Geometric: cross-entropy on the AOT class, MSE on the true AOT's parameters (each mapped to [0, 1]
within its valid range so that no parameter dominates), MSE on the pose's translation, and the Point2Mesh
point-to-surface loss of the observed cloud against the predicted AOT through `aot_core`'s
differentiable structure (it is what constrains the rotation, which symmetric shapes make
ambiguous for any direct regression).
Kinematic: cross-entropy on the joint type; `1 - cos` on the revolute axis (or `1 - |cos|`, its line:
`kinematic_loss`'s `axis_loss`) and on the prismatic direction;
L2 on the pivot (in units of the cloud's RMS radius, so that small and large objects weigh the same);
L1 on the motion amount. With the correspondence head (`correspondence.py`): L2 from each initial
group centre's match to where the true motion took it (`match_l2`, in cloud radii), cross-entropy
of its attention over the final group centres against the one nearest that place (`match_ce`: a
classification target trains matching faster than the L2 through the softmax alone), both on the
centres the final view still sees, and binary cross-entropy on whether it moved (`moving_bce`) and
whether the final view sees where it went (`visible_bce`); outlier centres, near neither the part nor
the static surface, are left out of all four.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from agents.aotnet import aot_adapter as aot
from agents.aotnet.data import PRISMATIC, REVOLUTE, GeometricBatch, KinematicBatch, joint_motion


def unit_params(names: list[str], template_id: Tensor, params: Tensor) -> Tensor:
    """Parameters (B, K) of templates `template_id` (B,) mapped to [0, 1] within their valid ranges."""
    out = torch.zeros_like(params)
    for i, name in enumerate(names):
        rows = template_id == i
        if rows.any():
            k = aot.template(name).num_params
            out[rows, :k] = aot.to_unit(name, params[rows, :k])
    return out


def point2mesh_term(names: list[str], template_id: Tensor, params: Tensor, pose: Tensor, cloud: Tensor) -> Tensor:
    """Mean point-to-surface distance of cloud (B, P, 3) to AOT `template_id` (B,) with
    params (B, K) and pose (B, 4, 4); a scalar, differentiable in params and pose."""
    total = cloud.new_zeros(())
    for i, name in enumerate(names):
        rows = (template_id == i).nonzero().flatten()
        if rows.numel():
            k = aot.template(name).num_params
            total = total + aot.point2mesh(name, params[rows, :k], pose[rows], cloud[rows]).sum()
    return total / cloud.shape[0]


def geometric_loss(out: dict[str, Tensor], batch: GeometricBatch, names: list[str],
                   p2m_weight: float = 1.0) -> tuple[Tensor, dict[str, Tensor]]:
    """The total loss and its terms (`ce`, `param_mse`, `translation_mse`, `point2mesh`)."""
    rows, tid = torch.arange(batch.cloud.shape[0], device=batch.cloud.device), batch.template_id
    mask = batch.param_mask.float()
    target = unit_params(names, tid, batch.params)
    param_mse = ((out["unit"][rows, tid] - target).pow(2) * mask).sum() / mask.sum().clamp(min=1)
    pose = out["pose"][rows, tid]
    translation_mse = (pose[:, :3, 3] - batch.pose[:, :3, 3]).pow(2).sum(-1).mean()
    p2m = point2mesh_term(names, tid, out["params"][rows, tid], pose, batch.cloud)
    terms = {"ce": F.cross_entropy(out["logits"], tid), "param_mse": param_mse,
             "translation_mse": translation_mse, "point2mesh": p2m}
    total = terms["ce"] + param_mse + translation_mse + p2m_weight * p2m
    return total, terms


def _masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    return (x * mask).sum() / mask.sum().clamp(min=1)


AxisLoss = Literal["signed", "line"]


def kinematic_loss(out: dict[str, Tensor], batch: KinematicBatch, axis_loss: AxisLoss = "signed"
                   ) -> tuple[Tensor, dict[str, Tensor]]:
    """The total loss and its terms (`ce`, `axis_cos`, `pivot_l2`, `direction_cos`, `amount_l1`).

    `axis_loss`: the revolute axis' term, `signed` (1 - cos: the axis whose positive turn is the
    motion) or `line` (1 - |cos|: the axis' line, either sign). Why `line`: while the network cannot
    yet tell which way a part turned, the signed term's gradients for the two signs cancel, and it
    learned nothing, not even the line (docs/aotnet.md, "Shipped weights"); the sign-free term
    learns some of the line, and the joint fit, which tries both turns, does not need the sign."""
    if axis_loss not in ("signed", "line"):
        raise ValueError(f"axis_loss must be 'signed' or 'line', got {axis_loss!r}")
    corr = correspondence_terms(out, batch) if "matched" in out else {}
    rev, pri = (batch.kind == REVOLUTE).float(), (batch.kind == PRISMATIC).float()
    pivot_target = (batch.pivot - out["centre"]) / out["scale"][:, None]
    amount_pred = torch.where(batch.kind == REVOLUTE, out["amount"][:, 0], out["amount"][:, 1] / out["scale"])
    amount_true = torch.where(batch.kind == REVOLUTE, batch.amount, batch.amount / out["scale"])
    cos = (out["axis"] * batch.axis).sum(-1)
    terms = {
        "ce": F.cross_entropy(out["logits"], batch.kind),
        "axis_cos": _masked_mean(1 - (cos if axis_loss == "signed" else cos.abs()), rev),
        "pivot_l2": _masked_mean((out["pivot_normalized"] - pivot_target).norm(dim=-1), rev),
        "direction_cos": _masked_mean(1 - (out["direction"] * batch.axis).sum(-1), pri),
        "amount_l1": (amount_pred - amount_true).abs().mean(),
    } | corr
    return sum(terms.values()), terms


OUTLIER_DISTANCE = 0.01
"""m: a group centre farther than this from both the part's clean render and the static surface is
an outlier (the renders' noise is 2 mm per axis), with no true match."""
VISIBLE_DISTANCE = 0.1
"""Cloud radii: a centre's true destination within this of a final point is in the final view (the
clouds' point spacing is ~0.05 radii)."""


def correspondence_targets(out: dict[str, Tensor], batch: KinematicBatch) -> dict[str, Tensor]:
    """Per initial group centre (B, G): `target` (B, G, 3, normalized frame), where the true motion
    took it (static centres stay); `moving`, whether it is on the moving part; `valid`, whether it
    is no outlier; `visible`, whether the final cloud has a point there; `nearest` (B, G) int64, the
    final group centre nearest its target."""
    centre, scale = out["centre"], out["scale"]
    world = centre[:, None] + scale[:, None, None] * out["centres0"]
    to_part = torch.cdist(world, batch.part_initial).min(-1).values
    to_static = torch.cdist(world, batch.static_surface).min(-1).values
    moving = to_part < to_static
    motion = joint_motion(batch.kind, batch.axis, batch.pivot, batch.amount)
    moved = torch.einsum("bij,bgj->bgi", motion[:, :3, :3], world) + motion[:, None, :3, 3]
    target = (torch.where(moving[..., None], moved, world) - centre[:, None]) / scale[:, None, None]
    final = (batch.final - centre[:, None]) / scale[:, None, None]
    return {"target": target, "moving": moving,
            "valid": torch.minimum(to_part, to_static) < OUTLIER_DISTANCE,
            "visible": torch.cdist(target, final).min(-1).values < VISIBLE_DISTANCE,
            "nearest": torch.cdist(target, out["centres1"]).argmin(-1)}


def correspondence_terms(out: dict[str, Tensor], batch: KinematicBatch) -> dict[str, Tensor]:
    t = correspondence_targets(out, batch)
    valid, seen = t["valid"].float(), (t["valid"] & t["visible"]).float()
    bce = lambda logit, label: F.binary_cross_entropy_with_logits(logit, label.float(), reduction="none")  # noqa: E731
    ce = F.cross_entropy(out["match_logits"].flatten(0, 1), t["nearest"].flatten(), reduction="none")
    return {"match_l2": _masked_mean((out["matched"] - t["target"]).norm(dim=-1), seen),
            "match_ce": _masked_mean(ce.view_as(seen), seen),
            "moving_bce": _masked_mean(bce(out["moving_logit"], t["moving"]), valid),
            "visible_bce": _masked_mean(bce(out["visible_logit"], t["visible"]), valid)}
