"""Composite AOTs: basic templates joined by composition (several parts) or inheritance (one part
with narrowed ranges and its own affordances), with the constraints between parameters declared once.

A `Composite` is declared by:
- `parts`: `Part(name, template, pose)`; `pose(c)` places the part in the composite frame
  ((B, 4, 4) from the dict `c` of all resolved parameter columns);
- `extra`: composite-level parameters (`ParamSpec`s), e.g. a drawer's width;
- `constraints`: `{"part.param": source}`, where source is another parameter's name (equality,
  e.g. `"bottom.radius": "wall.r_outer_bottom"`) or a function of `c`. Constrained parameters are
  derived, so they are *not* in the free parameter vector; they are resolved in declaration order;
- `ranges`: narrowed `(low, high)` for free part parameters;
- `grasps`: `[(part, indices), ...]` reusing the parts' own grasps, or a function of `c` returning
  (B, K, 4, 4) grasp frames in the composite frame.

The free parameter vector is `extra` followed by each part's unconstrained parameters
(`"<part>.<param>"`), in part order. The SDF is the union (min) of the parts' SDFs, which is exact
outside and on the surface when parts touch without interpenetrating (all composites here are built
that way); the mesh is the parts' meshes joined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import torch

from .geometric import CUBOID, CYLINDER, RING, TUBE, depth_into, grasp_frames, vec
from .meshing import SurfaceMesh, concat
from .params import ParamSpec
from .template import GeometricTemplate
from .transforms import apply, invert_rigid, make_pose, rot_x, rot_y

Tensor = torch.Tensor
C = dict[str, Tensor]


@dataclass(frozen=True)
class Part:
    """One basic (or composite) part of a composite."""

    name: str
    template: GeometricTemplate
    pose: Callable[[C], Tensor] | None = None
    """Part frame -> composite frame, from the resolved columns; identity if None."""


class Composite(GeometricTemplate):
    """A geometric AOT made of parts; see the module docstring for the declaration."""

    def __init__(self, name: str, doc: str, parts: Sequence[Part], extra: Sequence[ParamSpec] = (),
                 constraints: dict[str, str | Callable[[C], Tensor]] | None = None,
                 ranges: dict[str, tuple[float, float]] | None = None,
                 grasps: Sequence[tuple[str, Sequence[int]]] | Callable[[C], Tensor] = (),
                 axial_axis: int | None = None, flips: tuple = ()):
        self.parts = tuple(parts)
        self.constraints = dict(constraints or {})
        self._grasp_decl = grasps
        self.axial_axis, self.flips = axial_axis, flips
        ranges = dict(ranges or {})
        by_name = {p.name: p for p in self.parts}
        if len(by_name) != len(self.parts):
            raise ValueError(f"composite {name!r}: duplicate part names")
        known = {s.name for s in extra} | {f"{p.name}.{s.name}" for p in self.parts for s in p.template.specs}
        for key, src in self.constraints.items():
            if key not in known:
                raise ValueError(f"composite {name!r}: constraint on unknown parameter {key!r}")
            if isinstance(src, str) and src not in known:
                raise ValueError(f"composite {name!r}: constraint {key!r} = unknown parameter {src!r}")
        specs = list(extra)
        for part in self.parts:
            for s in part.template.specs:
                full = f"{part.name}.{s.name}"
                if full in self.constraints:
                    continue
                at_most = None if s.at_most is None else f"{part.name}.{s.at_most}"
                if at_most in self.constraints:
                    raise ValueError(f"composite {name!r}: {full!r} is bounded by the derived {at_most!r}; "
                                     "constrain both or neither")
                lo, hi = ranges.pop(full, (s.low, s.high))
                specs.append(s.renamed(full, at_most, lo, hi))
        if ranges:
            raise ValueError(f"composite {name!r}: ranges for unknown or derived parameters {sorted(ranges)}")
        for part_name, _ in (grasps if not callable(grasps) else ()):
            if part_name not in by_name:
                raise ValueError(f"composite {name!r}: grasps reuse unknown part {part_name!r}")
        super().__init__(name, tuple(specs), doc)

    # --- parameter resolution -------------------------------------------------------------
    def resolve(self, c: C) -> C:
        """Free columns -> all columns, derived ones included (constraints in declaration order)."""
        full = dict(c)
        for key, src in self.constraints.items():
            full[key] = full[src] if isinstance(src, str) else src(full)
        return full

    def _part_columns(self, part: Part, full: C) -> C:
        return {s.name: full[f"{part.name}.{s.name}"] for s in part.template.specs}

    def _part_pose(self, part: Part, full: C) -> Tensor:
        if part.pose is not None:
            return part.pose(full)
        ref = next(iter(full.values()))
        return make_pose(torch.eye(3, dtype=ref.dtype).expand(ref.shape[0], 3, 3))

    def part_params(self, params: Tensor) -> dict[str, Tensor]:
        """Each part's own parameter vector, constraints applied. params: (B, n) -> {part: (B, n_part)}."""
        full = self.resolve(self.columns(self.validate(params)))
        return {p.name: torch.stack([full[f"{p.name}.{s.name}"] for s in p.template.specs], -1) for p in self.parts}

    def basic_parts(self) -> list[tuple[str, GeometricTemplate]]:
        """(qualified name, basic template) of every basic part, nested composites flattened."""
        out = []
        for p in self.parts:
            if isinstance(p.template, Composite):
                out += [(f"{p.name}.{n}", t) for n, t in p.template.basic_parts()]
            else:
                out.append((p.name, p.template))
        return out

    # --- the template's parts ----------------------------------------------------------------
    def _sdf(self, x: Tensor, c: C) -> Tensor:
        full = self.resolve(c)
        d = [p.template._sdf(apply(invert_rigid(self._part_pose(p, full)).to(x.dtype), x), self._part_columns(p, full))
             for p in self.parts]
        return torch.stack(d, 0).amin(0)

    def _surface(self, c: C) -> SurfaceMesh:
        full = self.resolve(c)
        return concat([p.template._surface(self._part_columns(p, full)) for p in self.parts],
                      [self._part_pose(p, full) for p in self.parts])

    def _grasps(self, c: C) -> Tensor:
        full = self.resolve(c)
        if callable(self._grasp_decl):
            return self._grasp_decl(full)
        by_name = {p.name: p for p in self.parts}
        out = []
        for part_name, idx in self._grasp_decl:
            p = by_name[part_name]
            g = p.template._grasps(self._part_columns(p, full))[:, list(idx)]
            out.append(self._part_pose(p, full)[:, None] @ g)
        return torch.cat(out, 1)


# ----------------------------------------------------------------------------------------------
# Helpers for part poses.
def placed(rot: Callable[[Tensor], Tensor] | None, x=0.0, y=0.0, z=0.0) -> Callable[[C], Tensor]:
    """A pose function: optional fixed rotation, then a translation; x, y, z: floats or c -> (B,)."""

    def pose(c: C) -> Tensor:
        ref = next(iter(c.values()))
        t = torch.stack([v(c) if callable(v) else torch.full_like(ref, v) for v in (x, y, z)], -1)
        r = rot(torch.zeros_like(ref)) if rot is not None else torch.eye(3, dtype=ref.dtype).expand(ref.shape[0], 3, 3)
        return make_pose(r, t)

    return pose


def _fixed(fn, angle: float):
    return lambda zero: fn(zero + angle)


Z_TO_X = _fixed(rot_y, math.pi / 2)   # a part's z axis along the composite's +x
Z_TO_Y = _fixed(rot_x, -math.pi / 2)  # a part's z axis along the composite's +y
RX_PI = ((1, 0, 0), (0, -1, 0), (0, 0, -1))
RY_PI = ((-1, 0, 0), (0, 1, 0), (0, 0, -1))
RZ_PI = ((-1, 0, 0), (0, -1, 0), (0, 0, 1))

# Front-mounted parts (handles, knobs, panels, drawers) face +x: their mounting surface is the
# plane x = 0 behind them and a gripper approaches along -x.

BAR_HANDLE = Composite(
    "bar_handle", "A bar (cylinder along y) on two posts (cylinders along x) standing on the plane x = 0.",
    parts=[
        Part("bar", CYLINDER, placed(Z_TO_Y, x=lambda c: c["post_a.height"] + c["bar.radius"])),
        Part("post_a", CYLINDER, placed(Z_TO_X, x=lambda c: c["post_a.height"] / 2,
                                        y=lambda c: c["bar.height"] / 2 - c["post_a.radius"])),
        Part("post_b", CYLINDER, placed(Z_TO_X, x=lambda c: c["post_a.height"] / 2,
                                        y=lambda c: c["post_a.radius"] - c["bar.height"] / 2)),
    ],
    constraints={"post_b.radius": "post_a.radius", "post_b.height": "post_a.height"},
    ranges={"bar.radius": (0.005, 0.015), "bar.height": (0.08, 0.5),
            "post_a.radius": (0.003, 0.01), "post_a.height": (0.02, 0.06)},
    grasps=[("bar", (0, 1, 2))],  # the cylinder's side grasps: from the front, fingers across the bar
    flips=(RX_PI,),
)

RING_HANDLE = Composite(
    "ring_handle", "A bucket-style arc in the yz plane, apex at +z, its ends on the y axis (the pivot).",
    parts=[Part("arc", RING, placed(_fixed(rot_y, -math.pi / 2)))],
    extra=[ParamSpec("wire", 0.003, 0.015, "m", "radial thickness of the wire")],
    constraints={"arc.r_inner": lambda c: c["arc.r_outer"] - c["wire"]},
    ranges={"arc.r_outer": (0.05, 0.25), "arc.theta": (0.5 * math.pi, math.pi), "arc.height": (0.003, 0.015)},
    grasps=[("arc", (0, 1))],  # apex from above, and from the side
    flips=(RZ_PI,),
)

KNOB = Composite(
    "knob", "A round knob on the plane x = 0: a shaft and a cap, both along x.",
    parts=[
        Part("shaft", CYLINDER, placed(Z_TO_X, x=lambda c: c["shaft.height"] / 2)),
        Part("cap", CYLINDER, placed(Z_TO_X, x=lambda c: c["shaft.height"] + c["cap.height"] / 2)),
    ],
    ranges={"shaft.radius": (0.004, 0.015), "shaft.height": (0.005, 0.03),
            "cap.radius": (0.01, 0.035), "cap.height": (0.008, 0.03)},
    grasps=[("cap", (3, 4, 5, 6))],  # the cap's top grasps: along -x, fingers around the cap
    axial_axis=0,
)


def _lever_grasps(c: C) -> Tensor:
    """At the arm's end: from above (fingers across the width) and from the end (along -x)."""
    r, h, ln, t = c["hub.radius"], c["hub.height"], c["arm.size_x"], c["arm.size_z"]
    end = ln - r
    top = vec(end - torch.clamp(ln / 4, max=0.015), 0.0, h + t - depth_into(t), r)
    tip = vec(end - depth_into(ln), 0.0, h + t / 2, r)
    return grasp_frames([(0.0, 0.0, -1.0), (-1.0, 0.0, 0.0)], [(0.0, 1.0, 0.0), (0.0, 1.0, 0.0)], [top, tip])


LEVER = Composite(
    "lever", "A faucet lever: a hub (cylinder along z on the plane z = 0) and an arm along +x on top.",
    parts=[
        Part("hub", CYLINDER, placed(None, z=lambda c: c["hub.height"] / 2)),
        Part("arm", CUBOID, placed(None, x=lambda c: c["arm.size_x"] / 2 - c["hub.radius"],
                                   z=lambda c: c["hub.height"] + c["arm.size_z"] / 2)),
    ],
    ranges={"hub.radius": (0.008, 0.03), "hub.height": (0.01, 0.05), "arm.size_x": (0.06, 0.16),
            "arm.size_y": (0.008, 0.03), "arm.size_z": (0.005, 0.02)},
    grasps=_lever_grasps,
)


def _panel_grasps(c: C) -> Tensor:
    """Edge pinches at the free edge (+y; the hinge is at -y), approached along -y, at three heights."""
    w, h = c["slab.size_y"], c["slab.size_z"]
    y = w / 2 - depth_into(w)
    return grasp_frames([(0.0, -1.0, 0.0)] * 3, [(1.0, 0.0, 0.0)] * 3, [vec(0.0, y, k * h / 4, w) for k in (-1, 0, 1)])


PANEL = Composite(
    "panel", "A flat door or lid: a slab with its front face at +x and, by convention, its hinge edge at -y.",
    parts=[Part("slab", CUBOID)],
    ranges={"slab.size_x": (0.005, 0.06), "slab.size_y": (0.1, 1.2), "slab.size_z": (0.1, 2.0)},
    grasps=_panel_grasps,
    flips=(RY_PI,),
)


def _drawer_grasps(c: C) -> Tensor:
    """Pinches on the top edge of the front, approached from above, fingers across its thickness."""
    tf, w, h = c["front_thickness"], c["width"], c["height"]
    z = h / 2 - depth_into(h)
    return grasp_frames([(0.0, 0.0, -1.0)] * 3, [(1.0, 0.0, 0.0)] * 3,
                        [vec(-tf / 2, k * w / 4, z, w) for k in (-1, 0, 1)])


def _box_x(c: C) -> Tensor:
    """x of the drawer box's centre (behind the front)."""
    return -c["front_thickness"] - c["depth"] / 2


DRAWER = Composite(
    "drawer", "An open box behind a front panel; the front's outer face is the plane x = 0, the box extends to -x.",
    parts=[
        Part("front", CUBOID, placed(None, x=lambda c: -c["front_thickness"] / 2)),
        Part("bottom", CUBOID, placed(None, x=_box_x, z=lambda c: (c["wall"] - c["height"]) / 2)),
        Part("left", CUBOID, placed(None, x=_box_x, y=lambda c: (c["width"] - c["wall"]) / 2, z=lambda c: c["wall"] / 2)),
        Part("right", CUBOID, placed(None, x=_box_x, y=lambda c: (c["wall"] - c["width"]) / 2, z=lambda c: c["wall"] / 2)),
        Part("back", CUBOID, placed(None, x=lambda c: -c["front_thickness"] - c["depth"] + c["wall"] / 2,
                                    z=lambda c: c["wall"] / 2)),
    ],
    extra=[
        ParamSpec("width", 0.2, 0.9, "m", "extent along y"),
        ParamSpec("depth", 0.2, 0.7, "m", "extent of the box along x, behind the front"),
        ParamSpec("height", 0.08, 0.35, "m", "extent along z"),
        ParamSpec("wall", 0.005, 0.02, "m", "thickness of the box's walls and bottom"),
        ParamSpec("front_thickness", 0.01, 0.03, "m", "thickness of the front panel"),
    ],
    constraints={
        "front.size_x": "front_thickness", "front.size_y": "width", "front.size_z": "height",
        "bottom.size_x": "depth", "bottom.size_y": "width", "bottom.size_z": "wall",
        "left.size_x": "depth", "left.size_y": "wall", "left.size_z": lambda c: c["height"] - c["wall"],
        "right.size_x": "depth", "right.size_y": "wall", "right.size_z": lambda c: c["height"] - c["wall"],
        "back.size_x": "wall", "back.size_y": lambda c: c["width"] - 2 * c["wall"],
        "back.size_z": lambda c: c["height"] - c["wall"],
    },
    grasps=_drawer_grasps,
)

ROUND_CONTAINER = Composite(
    "round_container", "A bucket or pot: a tube wall on a cylinder bottom (paper: cylinder.R = tube.R_o_bottom).",
    parts=[
        Part("wall", TUBE),
        Part("bottom", CYLINDER, placed(None, z=lambda c: -(c["wall.height"] + c["bottom.height"]) / 2)),
    ],
    extra=[ParamSpec("wall_thickness", 0.002, 0.02, "m", "radial thickness of the wall")],
    constraints={
        "wall.r_inner_bottom": lambda c: c["wall.r_outer_bottom"] - c["wall_thickness"],
        "wall.r_inner_top": lambda c: c["wall.r_outer_top"] - c["wall_thickness"],
        "bottom.radius": "wall.r_outer_bottom",
    },
    ranges={"wall.r_outer_bottom": (0.05, 0.3), "wall.r_outer_top": (0.05, 0.3), "wall.height": (0.05, 0.5),
            "bottom.height": (0.003, 0.03)},
    grasps=[("wall", (0, 1, 2, 3))],  # reuses the tube's rim grasps
    axial_axis=2,
)

COMPOSITES: tuple[Composite, ...] = (BAR_HANDLE, RING_HANDLE, KNOB, LEVER, PANEL, DRAWER, ROUND_CONTAINER)
