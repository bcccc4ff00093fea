"""Accuracy numbers of AOTNet's predictions against ground truth (used by training logs and the bench)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from agents.aotnet.data import PRISMATIC, REVOLUTE


def angle_deg(a: Tensor, b: Tensor, signed: bool = True) -> Tensor:
    """Angle between unit vectors a, b (N, 3) in degrees; `signed=False` ignores the sign (lines)."""
    c = (a * b).sum(-1)
    c = c if signed else c.abs()
    return torch.rad2deg(torch.acos(c.clamp(-1.0, 1.0)))


def mask_iou(truth: Tensor, found: Tensor) -> float:
    """Intersection over union of two (N,) bool masks of one cloud (0 where both are empty)."""
    return float((truth & found).sum() / (truth | found).sum().clamp(min=1))


def point_line_distance(p: Tensor, origin: Tensor, direction: Tensor) -> Tensor:
    """Distance of points p (N, 3) to the lines through origin (N, 3) along unit direction (N, 3)."""
    d = p - origin
    return (d - (d * direction).sum(-1, keepdim=True) * direction).norm(dim=-1)


@torch.no_grad()
def geometric_metrics(out: dict[str, Tensor], template_id: Tensor, params: Tensor, mask: Tensor,
                      names: list[str]) -> dict:
    """Classification accuracy and, per template, the mean absolute parameter error (template units,
    metres for lengths) of the true template's head."""
    rows = torch.arange(template_id.shape[0])
    res = {"accuracy": float((out["logits"].argmax(-1) == template_id).float().mean()), "per_template": {}}
    err = (out["params"][rows, template_id] - params).abs()
    for i, name in enumerate(names):
        sel = template_id == i
        if sel.any():
            e = err[sel][mask[sel]]
            res["per_template"][name] = {
                "n": int(sel.sum()),
                "accuracy": float((out["logits"][sel].argmax(-1) == i).float().mean()),
                "param_abs_error": float(e.mean()),
            }
    return res


@torch.no_grad()
def kinematic_metrics(out: dict[str, Tensor], kind: Tensor, axis: Tensor, pivot: Tensor) -> dict:
    """Joint-type accuracy; for revolute pairs the axis angle error (deg), the same ignoring the sign
    (the axis' line), and the pivot's distance to the true axis line (m); for prismatic pairs the
    direction error (deg). Medians and means. The same, prefixed `matched_`, for the joint solved
    from the correspondence head's matches where the net has one."""
    rev, pri = kind == REVOLUTE, kind == PRISMATIC
    res: dict = {"joint_type_accuracy": float((out["logits"].argmax(-1) == kind).float().mean()),
                 "n_revolute": int(rev.sum()), "n_prismatic": int(pri.sum())}

    def stats(prefix: str, x: Tensor) -> None:
        res[f"{prefix}_median"] = float(x.median()) if x.numel() else math.nan
        res[f"{prefix}_mean"] = float(x.mean()) if x.numel() else math.nan

    # The estimator's joint, then the one solved from the correspondence head's matches if any.
    for p in ("", "matched_") if "matched_axis" in out else ("",):
        stats(f"{p}axis_error_deg", angle_deg(out[p + "axis"][rev], axis[rev]))
        stats(f"{p}axis_line_error_deg", angle_deg(out[p + "axis"][rev], axis[rev], signed=False))  # either sign
        stats(f"{p}pivot_error_m", point_line_distance(out[p + "pivot"][rev], pivot[rev], axis[rev]))
        stats(f"{p}direction_error_deg", angle_deg(out[p + "direction"][pri], axis[pri]))
    return res
