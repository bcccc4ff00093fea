"""AOTNet's one door to the AOT library (`aot_core`).

Everything AOTNet needs from the templates (names, parameter ranges, the partial-view renderer,
cameras, sensor augmentation, Point2Mesh, composite parts) goes through these few functions, so a
change in `aot_core`'s API is absorbed here. AOTNet has no geometry or renderer of its own.
"""

from __future__ import annotations

from functools import lru_cache

import aot_core
import torch
from torch import Tensor


def geometric_names() -> list[str]:
    """Sorted names of the geometric AOTs AOTNet classifies (basic and composite)."""
    return list(aot_core.names(kind="geometric"))


def template(name: str):
    """The `aot_core` template (KeyError listing the valid names if unknown)."""
    return aot_core.get(name)


@lru_cache(maxsize=None)
def param_range(name: str) -> tuple[Tensor, Tensor]:
    """(low, high): (num_params,) each, the static range of a template's parameters."""
    t = template(name)
    return t.param_low.float(), t.param_high.float()


@lru_cache(maxsize=None)
def _bounds(name: str) -> tuple[tuple[int, int], ...]:
    """(column, column it may not exceed) for each `at_most` constraint, in column order."""
    t = template(name)
    index = {n: i for i, n in enumerate(t.param_names)}
    return tuple((i, index[s.at_most]) for i, s in enumerate(t.specs) if s.at_most is not None)


def from_unit(name: str, unit: Tensor) -> Tensor:
    """unit (B, n) in [0, 1] -> valid params (B, n): column j is `low + u * (high' - low)` with
    `high' = min(high, the column it may not exceed)`, exactly as `aot_core` samples them, so any
    unit vector maps to a valid instance (the network can never emit an invalid one)."""
    low, high = (v.to(unit.device) for v in param_range(name))
    cols = list((low + unit * (high - low)).unbind(-1))
    for j, other in _bounds(name):
        hi = torch.minimum(high[j].expand_as(cols[other]), cols[other])
        lo = torch.minimum(low[j].expand_as(hi), hi)
        cols[j] = lo + unit[:, j] * (hi - lo)
    return torch.stack(cols, -1)


def to_unit(name: str, params: Tensor) -> Tensor:
    """The inverse of `from_unit`: valid params (B, n) -> (B, n) in [0, 1]."""
    low, high = (v.to(params.device) for v in param_range(name))
    unit = (params - low) / (high - low).clamp(min=1e-9)
    cols = list(unit.unbind(-1))
    for j, other in _bounds(name):
        hi = torch.minimum(high[j].expand_as(params[:, other]), params[:, other])
        lo = torch.minimum(low[j].expand_as(hi), hi)
        cols[j] = (params[:, j] - lo) / (hi - lo).clamp(min=1e-9)
    return torch.stack(cols, -1).clamp(0.0, 1.0)


def render_partial(name: str, params: Tensor, pose: Tensor, camera: Tensor, n: int, seed: int) -> Tensor:
    """Single-view visible points: params (B, n_params), pose (B, 4, 4), camera (B, 3) -> (B, n, 3) world."""
    return aot_core.render_partial(template(name), params, n, camera, pose=pose, seed=seed).detach()


def cameras(name: str, params: Tensor, pose: Tensor, seed: int) -> Tensor:
    """(B, 3) random camera positions in front of each instance (the template's +x side), world frame."""
    return aot_core.random_cameras(template(name), params, pose=pose, seed=seed)


def size(name: str, params: Tensor) -> Tensor:
    """(B,) largest bounding-box side of each instance."""
    return template(name).size(params)


def augment(cloud: Tensor, noise_std: float, dropout: float, outlier_ratio: float, seed: int) -> Tensor:
    """aot_core's sensor corruption (noise, dropout, outliers), size kept: (B, P, 3) -> (B, P, 3)."""
    return aot_core.augment(cloud, noise_std=noise_std, dropout=dropout, outlier_ratio=outlier_ratio, seed=seed)


def point2mesh(name: str, params: Tensor, pose: Tensor, cloud: Tensor) -> Tensor:
    """Point-to-surface loss of observed cloud (B, P, 3) against instances params (B, n), pose (B, 4, 4)
    -> (B,) mean distances; differentiable in params and pose (aot_core's `point2mesh_loss`)."""
    return aot_core.point2mesh_loss(template(name), params, cloud, pose=pose, reduction="batch")


def parts(name: str) -> list[tuple[str, list[int]]]:
    """The basic parts of a template, each with the indices of the free parameters it owns.

    A basic template is one part that owns all its parameters. A composite's free parameters are
    named `<part>.<param>` (aot_core's convention); parameters its constraints fix (a bucket
    bottom's radius = the wall's bottom radius) are not in that vector, so they are never predicted.
    Free parameters without a part prefix (the composite's own `extra` ones) form one more group,
    `_whole`.
    """
    names = list(template(name).param_names)
    if not any("." in n for n in names):
        return [(name, list(range(len(names))))]
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        groups.setdefault(n.split(".", 1)[0] if "." in n else "_whole", []).append(i)
    return list(groups.items())
