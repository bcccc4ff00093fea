"""Kinematic AOTs: revolute and prismatic joints.

Axis parameterisation (both joints): a unit vector from two angles,
`axis = (sin(theta) cos(phi), sin(theta) sin(phi), cos(theta))` with `theta` in [0, π/2] and `phi`
in [-π, π]. Canonicalisation (so a joint has one parameter vector): the axis points into the upper
hemisphere (z >= 0; flipping the axis and negating the range is the same joint); on the equator
(theta = π/2) phi lies in [-π/2, π/2); at the pole phi = 0. A revolute joint's pivot is any point of
its axis; `canonical_params` moves it to the axis point closest to the frame's origin.
`encode(axis, pivot, lower, upper)` builds canonical parameters from an estimated joint.

Ranges: `lower` in [-π, 0] (or [-1, 0] m) and `upper` in [0, π] (or [0, 1] m); q = 0 is the state
the part was observed in.
"""

from __future__ import annotations

import math

import torch

from .params import ParamSpec
from .safe import safe_norm
from .template import KinematicTemplate
from .transforms import make_pose, rodrigues

Tensor = torch.Tensor
C = dict[str, Tensor]

_AXIS_SPECS = (
    ParamSpec("theta", 0.0, math.pi / 2, "rad", "polar angle of the axis from +z (upper hemisphere)"),
    ParamSpec("phi", -math.pi, math.pi, "rad", "azimuth of the axis about z, from +x"),
)


def axis_from_angles(theta: Tensor, phi: Tensor) -> Tensor:
    """(B,), (B,) -> (B, 3) unit axes."""
    st = torch.sin(theta)
    return torch.stack([st * torch.cos(phi), st * torch.sin(phi), torch.cos(theta)], -1)


def angles_from_axis(axis: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Canonical (theta, phi) of axes (B, 3), and the sign (B,) that was applied (-1 where flipped)."""
    a = axis / safe_norm(axis, keepdim=True).clamp_min(1e-12)
    eq = a[:, 2].abs() < 1e-7
    # Upper hemisphere; on the equator phi in [-π/2, π/2), i.e. x > 0, or x = 0 and y < 0.
    flip = (a[:, 2] < 0) | (eq & ((a[:, 0] < 0) | ((a[:, 0] == 0) & (a[:, 1] > 0))))
    sign = torch.where(flip, -torch.ones_like(a[:, 0]), torch.ones_like(a[:, 0]))
    a = a * sign[:, None]
    theta = torch.acos(a[:, 2].clamp(-1.0, 1.0))
    rho = safe_norm(a[:, :2])
    phi = torch.where(rho > 1e-9, torch.atan2(a[:, 1], torch.where(rho > 1e-9, a[:, 0], torch.ones_like(rho))),
                      torch.zeros_like(rho))
    return theta, phi, sign


def perpendicular(axis: Tensor) -> Tensor:
    """A unit vector perpendicular to each unit axis (B, 3) -> (B, 3), continuous away from the switch."""
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    least = axis.abs().argmin(-1)
    v = torch.cross(axis, eye[least], dim=-1)
    return v / safe_norm(v, keepdim=True).clamp_min(1e-12)


class Revolute(KinematicTemplate):
    def __init__(self):
        super().__init__("revolute", _AXIS_SPECS + (
            ParamSpec("pivot_x", -2.0, 2.0, "m", "x of a point on the axis"),
            ParamSpec("pivot_y", -2.0, 2.0, "m", "y of a point on the axis"),
            ParamSpec("pivot_z", -2.0, 2.0, "m", "z of a point on the axis"),
            ParamSpec("lower", -math.pi, 0.0, "rad", "lowest joint angle"),
            ParamSpec("upper", 0.0, math.pi, "rad", "highest joint angle"),
        ), "A hinge: rotation by q about an axis through a pivot (Rodrigues), force tangent to the arc.")

    def axis(self, params: Tensor) -> Tensor:
        """params: (B, n) -> (B, 3) unit axes."""
        c = self.columns(self.validate(params))
        return axis_from_angles(c["theta"], c["phi"])

    def pivot(self, params: Tensor) -> Tensor:
        """params: (B, n) -> (B, 3)."""
        c = self.columns(self.validate(params))
        return torch.stack([c["pivot_x"], c["pivot_y"], c["pivot_z"]], -1)

    def _transform(self, c: C, q: Tensor) -> Tensor:
        a = axis_from_angles(c["theta"], c["phi"])
        p = torch.stack([c["pivot_x"], c["pivot_y"], c["pivot_z"]], -1)
        r = rodrigues(a, q)
        return make_pose(r, p - (r @ p[..., None]).squeeze(-1))

    def _force(self, c: C, x: Tensor) -> Tensor:
        """Normalised axis × (x - pivot); on the axis itself, a fixed unit vector perpendicular to it."""
        a = axis_from_angles(c["theta"], c["phi"])[:, None].to(x.dtype)
        p = torch.stack([c["pivot_x"], c["pivot_y"], c["pivot_z"]], -1)[:, None].to(x.dtype)
        t = torch.cross(a.expand_as(x), x - p, dim=-1)
        n = safe_norm(t, keepdim=True)
        ok = n > 1e-6  # within a micrometre of the axis the tangent is numerical noise
        return torch.where(ok, t / torch.where(ok, n, torch.ones_like(n)), perpendicular(a[:, 0])[:, None].expand_as(x))

    def encode(self, axis: Tensor, pivot: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
        """Canonical params from a joint: axis (B, 3) (any length), pivot (B, 3), range (B,), (B,) -> (B, n).

        A flipped axis gets the negated range; the pivot becomes the axis point nearest the origin.
        Raises ValueError if the result is out of range.
        """
        theta, phi, sign = angles_from_axis(axis)
        a = axis_from_angles(theta, phi)
        piv = pivot - (pivot * a).sum(-1, keepdim=True) * a
        lo, hi = torch.where(sign > 0, lower, -upper), torch.where(sign > 0, upper, -lower)
        return self.validate(torch.stack([theta, phi, piv[:, 0], piv[:, 1], piv[:, 2], lo, hi], -1))

    def canonical_params(self, params: Tensor) -> Tensor:
        """Same joint, canonical form (pivot nearest the origin). (B, n) -> (B, n)."""
        c = self.columns(self.validate(params))
        return self.encode(axis_from_angles(c["theta"], c["phi"]), self.pivot(params), c["lower"], c["upper"])


class Prismatic(KinematicTemplate):
    def __init__(self):
        super().__init__("prismatic", _AXIS_SPECS + (
            ParamSpec("lower", -1.0, 0.0, "m", "lowest joint displacement"),
            ParamSpec("upper", 0.0, 1.0, "m", "highest joint displacement"),
        ), "A slider: translation by q along a direction; the force is that direction.")

    def axis(self, params: Tensor) -> Tensor:
        """params: (B, n) -> (B, 3) unit directions."""
        c = self.columns(self.validate(params))
        return axis_from_angles(c["theta"], c["phi"])

    def _transform(self, c: C, q: Tensor) -> Tensor:
        d = axis_from_angles(c["theta"], c["phi"])
        return make_pose(torch.eye(3, dtype=d.dtype).expand(d.shape[0], 3, 3), q[:, None] * d)

    def _force(self, c: C, x: Tensor) -> Tensor:
        return axis_from_angles(c["theta"], c["phi"])[:, None].to(x.dtype).expand_as(x)

    def encode(self, axis: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
        """Canonical params from a direction (B, 3) and a range (B,), (B,) -> (B, n)."""
        theta, phi, sign = angles_from_axis(axis)
        lo, hi = torch.where(sign > 0, lower, -upper), torch.where(sign > 0, upper, -lower)
        return self.validate(torch.stack([theta, phi, lo, hi], -1))


REVOLUTE, PRISMATIC = Revolute(), Prismatic()
KINEMATIC = (REVOLUTE, PRISMATIC)
