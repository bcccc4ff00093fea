"""Basic geometric AOTs: cuboid, cylinder, ring, tube.

Frames: every shape is centred at its template origin; z is the axis of cylinders, rings and tubes;
a ring's arc is symmetric about +x. SDFs are exact (the true signed Euclidean distance) and use the
gradient-safe helpers of `aot_core.safe`, so gradients stay finite on axes and at degenerate
parameters (zero thickness, an arc angle of 0 or 2π).

Grasps follow the gripper convention of `aot_core.template` (z approaches, y closes the fingers).
The tool centre point sits `GRASP_DEPTH` behind the surface it approaches, or at mid-thickness
when the part is thinner than twice that, so it is always inside the grasped material.
"""

from __future__ import annotations

import math

import torch

from .meshing import REVOLVE_SEGMENTS, SurfaceMesh, box, revolve
from .params import ParamSpec
from .safe import extrude, safe_div, safe_norm, segment_distance
from .template import GeometricTemplate
from .transforms import frame_from_axes

Tensor = torch.Tensor
C = dict[str, Tensor]

GRASP_DEPTH = 0.01
"""Metres between the approached surface and the grasp's tool centre point (capped at half-thickness)."""

_BIG = 1e9


def depth_into(thickness: Tensor) -> Tensor:
    """How far behind the surface the TCP goes for a part of this thickness (B,) -> (B,)."""
    return torch.minimum(thickness / 2, torch.full_like(thickness, GRASP_DEPTH))


def grasp_frames(approach: list[tuple[float, float, float] | Tensor], close: list, origin: list) -> Tensor:
    """Stack K grasp frames; each entry is a (B, 3) tensor or a constant 3-tuple. -> (B, K, 4, 4)."""
    ref = next(o for o in origin if isinstance(o, torch.Tensor))

    def as_t(v):
        return v if isinstance(v, torch.Tensor) else torch.tensor(v, dtype=ref.dtype).expand_as(ref)

    return torch.stack([frame_from_axes(as_t(a), as_t(c), as_t(o)) for a, c, o in zip(approach, close, origin)], 1)


def vec(x: Tensor | float, y: Tensor | float, z: Tensor | float, like: Tensor) -> Tensor:
    """(B, 3) from scalars or (B,) tensors."""
    return torch.stack([torch.as_tensor(v, dtype=like.dtype).expand_as(like) for v in (x, y, z)], -1)


def convex_polygon_sdf(p: Tensor, poly: Tensor, surface_edge: Tensor) -> Tensor:
    """Exact 2D SDF of a convex CCW polygon, counting only edges flagged as surface.

    p: (B, P, 2); poly: (B, L, 2); surface_edge: (B, L) bool (edge i joins vertex i and i+1).
    Non-surface edges (e.g. a revolved profile's edge on the axis) bound the inside test but are
    not distances; they and zero-length edges are left out of the inside test (a non-surface edge
    must bound a half-plane that holds every query point, e.g. rho >= 0). -> (B, P).
    """
    a = poly[:, None]
    e = torch.roll(poly, -1, dims=1)[:, None] - a  # (B, 1, L, 2)
    w = p[:, :, None] - a  # (B, P, L, 2)
    dseg = segment_distance(p[:, :, None], a, a + e)
    dseg = torch.where(surface_edge[:, None], dseg, torch.full_like(dseg, _BIG))
    elen = safe_norm(e)
    side = safe_div(w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0], elen)  # > 0: outside this edge
    side = torch.where((elen > 1e-12) & surface_edge[:, None], side, torch.full_like(side, -_BIG))
    d = dseg.amin(-1)
    return torch.where(side.amax(-1) < 0, -d, d)


class Revolved(GeometricTemplate):
    """A solid of revolution about z from a convex CCW (rho, z) profile; SDF and mesh share it."""

    axial_axis = 2
    axis_edges: tuple[int, ...] = ()
    """Profile edges that always lie on the axis (no surface)."""

    def _profile(self, c: C) -> Tensor:
        """-> (B, 4, 2) convex CCW (rho, z) profile."""
        raise NotImplementedError

    def _sdf(self, x: Tensor, c: C) -> Tensor:
        prof = self._profile(c).to(x.dtype)
        rz = torch.stack([safe_norm(x[..., :2]), x[..., 2]], -1)
        on_axis = (prof[..., 0] <= 0) & (torch.roll(prof, -1, 1)[..., 0] <= 0)
        return convex_polygon_sdf(rz, prof, ~on_axis)

    def _surface(self, c: C) -> SurfaceMesh:
        prof = self._profile(c)
        zero = torch.zeros_like(prof[:, 0, 0])
        return revolve(prof, zero - math.pi, zero + math.pi, REVOLVE_SEGMENTS, caps=False, axis_edges=self.axis_edges)


class Cuboid(GeometricTemplate):
    flips = (((1, 0, 0), (0, -1, 0), (0, 0, -1)), ((-1, 0, 0), (0, 1, 0), (0, 0, -1)),
             ((-1, 0, 0), (0, -1, 0), (0, 0, 1)))

    def __init__(self):
        super().__init__("cuboid", (
            ParamSpec("size_x", 0.0, 2.0, "m", "full extent along x (the front face is +x)"),
            ParamSpec("size_y", 0.0, 2.0, "m", "full extent along y"),
            ParamSpec("size_z", 0.0, 2.0, "m", "full extent along z"),
        ), "A box centred at the origin. Symmetric under 180° turns about x, y, z (see canonical_pose).")

    def _half(self, c: C) -> Tensor:
        return torch.stack([c["size_x"], c["size_y"], c["size_z"]], -1) / 2

    def _sdf(self, x: Tensor, c: C) -> Tensor:
        q = x.abs() - self._half(c)[:, None].to(x.dtype)
        return safe_norm(q.clamp_min(0.0)) + q.amax(-1).clamp_max(0.0)

    def _surface(self, c: C) -> SurfaceMesh:
        return box(self._half(c))

    def _grasps(self, c: C) -> Tensor:
        sx, sz = c["size_x"], c["size_z"]
        front = vec(sx / 2 - depth_into(sx), 0.0, 0.0, sx)
        top = vec(0.0, 0.0, sz / 2 - depth_into(sz), sz)
        down, back = (0.0, 0.0, -1.0), (-1.0, 0.0, 0.0)
        return grasp_frames([back, back, down, down], [(0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)],
                            [front, front, top, top])


class Cylinder(Revolved):
    flips = (((1, 0, 0), (0, -1, 0), (0, 0, -1)),)
    axis_edges = (3,)

    def __init__(self):
        super().__init__("cylinder", (
            ParamSpec("radius", 0.002, 1.0, "m", "radius"),
            ParamSpec("height", 0.0, 2.0, "m", "length along z, centred"),
        ), "A solid cylinder along z. Spin about z and the z-flip are symmetries (see canonical_pose).")

    def _profile(self, c: C) -> Tensor:
        r, h = c["radius"], c["height"] / 2
        z = torch.zeros_like(r)
        return torch.stack([torch.stack(v, -1) for v in ((z, -h), (r, -h), (r, h), (z, h))], 1)

    def _grasps(self, c: C) -> Tensor:
        r, h = c["radius"], c["height"]
        side = [vec(r - depth_into(2 * r), 0.0, k * h / 4, r) for k in (-1, 0, 1)]
        top = vec(0.0, 0.0, h / 2 - depth_into(h), r)
        spins = [(math.cos(a), math.sin(a), 0.0) for a in (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)]
        return grasp_frames([(-1.0, 0.0, 0.0)] * 3 + [(0.0, 0.0, -1.0)] * 4, [(0.0, 1.0, 0.0)] * 3 + spins,
                            side + [top] * 4)


class Tube(Revolved):
    def __init__(self):
        super().__init__("tube", (
            ParamSpec("r_outer_bottom", 0.01, 0.6, "m", "outer radius at the bottom (z = -height/2)"),
            ParamSpec("r_inner_bottom", 0.0, 0.6, "m", "inner radius at the bottom", at_most="r_outer_bottom"),
            ParamSpec("r_outer_top", 0.01, 0.6, "m", "outer radius at the top (z = +height/2)"),
            ParamSpec("r_inner_top", 0.0, 0.6, "m", "inner radius at the top", at_most="r_outer_top"),
            ParamSpec("height", 0.01, 1.0, "m", "length along z, centred"),
        ), "A frustum shell (open at both ends) along z. Spin about z is a symmetry.")

    def _profile(self, c: C) -> Tensor:
        h = c["height"] / 2
        pts = ((c["r_inner_bottom"], -h), (c["r_outer_bottom"], -h), (c["r_outer_top"], h), (c["r_inner_top"], h))
        return torch.stack([torch.stack(v, -1) for v in pts], 1)

    def _grasps(self, c: C) -> Tensor:
        """Four rim pinches from above, fingers closing radially across the wall."""
        h = c["height"]
        zt = h / 2 - depth_into(h)
        top, bottom = (c["r_outer_top"] + c["r_inner_top"]) / 2, (c["r_outer_bottom"] + c["r_inner_bottom"]) / 2
        mid = bottom + (top - bottom) * (zt / h + 0.5)  # the wall's mid-radius at the TCP's height
        angles = [k * math.pi / 2 for k in range(4)]
        return grasp_frames([(0.0, 0.0, -1.0)] * 4, [(math.cos(a), math.sin(a), 0.0) for a in angles],
                            [vec(mid * math.cos(a), mid * math.sin(a), zt, h) for a in angles])


class Ring(GeometricTemplate):
    flips = (((1, 0, 0), (0, -1, 0), (0, 0, -1)),)

    def __init__(self):
        super().__init__("ring", (
            ParamSpec("r_outer", 0.01, 0.5, "m", "outer radius"),
            ParamSpec("r_inner", 0.0, 0.5, "m", "inner radius", at_most="r_outer"),
            ParamSpec("theta", 0.0, 2 * math.pi, "rad", "arc angle, symmetric about +x"),
            ParamSpec("height", 0.0, 0.2, "m", "extent along z, centred"),
        ), "An annular sector in the xy plane (|angle| <= theta/2 from +x) extruded along z (paper Fig. 3).")

    def _sdf(self, x: Tensor, c: C) -> Tensor:
        ro, ri, th, h = (c[k].to(x.dtype)[:, None] for k in ("r_outer", "r_inner", "theta", "height"))
        p = torch.stack([x[..., 0], x[..., 1].abs()], -1)  # fold: the shape is symmetric in y
        ca, sa = torch.cos(th / 2), torch.sin(th / 2)
        r = safe_norm(p)
        d_rad = (r - (ro + ri) / 2).abs() - (ro - ri) / 2
        d_cap = segment_distance(p, torch.stack([ri * ca, ri * sa], -1), torch.stack([ro * ca, ro * sa], -1))
        in_wedge = p[..., 0] * sa - p[..., 1] * ca >= 0
        d2 = torch.where(in_wedge, torch.where(d_rad > 0, d_rad, torch.maximum(d_rad, -d_cap)), d_cap)
        return extrude(d2, x[..., 2], h / 2)

    def _surface(self, c: C) -> SurfaceMesh:
        ro, ri, th, h = c["r_outer"], c["r_inner"], c["theta"], c["height"] / 2
        prof = torch.stack([torch.stack(v, -1) for v in ((ri, -h), (ro, -h), (ro, h), (ri, h))], 1)
        return revolve(prof, -th / 2, th / 2, REVOLVE_SEGMENTS, caps=True)

    def _grasps(self, c: C) -> Tensor:
        """At the arc's apex (+x): radially from outside (fingers across the height) and along -z."""
        ro, ri, h = c["r_outer"], c["r_inner"], c["height"]
        mid = (ro + ri) / 2
        apex = vec(ro - depth_into(ro - ri), 0.0, 0.0, ro)
        above = vec(mid, 0.0, h / 2 - depth_into(h), ro)
        return grasp_frames([(-1.0, 0.0, 0.0), (0.0, 0.0, -1.0)], [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0)], [apex, above])


CUBOID, CYLINDER, RING, TUBE = Cuboid(), Cylinder(), Ring(), Tube()
BASIC_GEOMETRIC: tuple[GeometricTemplate, ...] = (CUBOID, CYLINDER, RING, TUBE)
