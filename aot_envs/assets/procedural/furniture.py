"""Cabinet building blocks shared by the box-shaped categories: carcass panels, doors, drawers.

StorageFurniture, Table, Microwave, Refrigerator, Safe, WashingMachine and Window fronts are all
made of these. Front faces -x; "left" and "right" are as seen from the front (left = +y).
Doors overlay their opening and hinge on their back face, so they swing out (-x) without
touching the carcass; drawers run on -x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import mesh
from .model import HINGE, SLIDER, Link, ObjectModel
from .parts import make_handle

GAP = 0.002
"""Clearance between a closed front and the carcass, so parts never start in contact."""
OPEN_DIR = np.array([-1.0, 0.0, 0.0])

# Plausible colour sets: (body, front, handle).
PALETTES = (
    ((0.78, 0.62, 0.43), (0.80, 0.65, 0.46), (0.25, 0.25, 0.27)),   # oak
    ((0.93, 0.93, 0.91), (0.95, 0.95, 0.93), (0.70, 0.71, 0.73)),   # white + steel
    ((0.36, 0.24, 0.16), (0.40, 0.27, 0.18), (0.80, 0.68, 0.35)),   # walnut + brass
    ((0.30, 0.33, 0.36), (0.55, 0.60, 0.64), (0.12, 0.12, 0.12)),   # grey + black
    ((0.62, 0.70, 0.66), (0.66, 0.75, 0.70), (0.85, 0.85, 0.86)),   # sage + chrome
)


@dataclass(frozen=True)
class Style:
    body: tuple
    front: tuple
    handle: tuple
    material: str = "wood"
    front_material: str = "wood"


def pick_style(rng: np.random.Generator, material: str = "wood", front_material: str | None = None) -> Style:
    body, front, handle = PALETTES[int(rng.integers(len(PALETTES)))]
    return Style(body, front, handle, material, front_material or material)


@dataclass(frozen=True)
class Rect:
    """An opening in the front plane: y in [y0, y1], z in [z0, z1]."""

    y0: float
    y1: float
    z0: float
    z1: float

    @property
    def width(self) -> float:
        return self.y1 - self.y0

    @property
    def height(self) -> float:
        return self.z1 - self.z0

    def grow(self, d: float) -> "Rect":
        return Rect(self.y0 - d, self.y1 + d, self.z0 - d, self.z1 + d)


def carcass(model: ObjectModel, link: Link, x0: float, x1: float, y0: float, y1: float, z0: float, z1: float,
            t: float, style: Style, bevel: float = 0.003, back: bool = True) -> None:
    """Five boards (top, bottom, sides, back) of an open-front box; front face at x = x0."""
    d, zc, yc = x1 - x0, 0.5 * (z0 + z1), 0.5 * (y0 + y1)
    boards = [
        mesh.box((x0 + d / 2, yc, z1 - t / 2), (d, y1 - y0, t), bevel),
        mesh.box((x0 + d / 2, yc, z0 + t / 2), (d, y1 - y0, t), bevel),
        mesh.box((x0 + d / 2, y0 + t / 2, zc), (d, t, z1 - z0 - 2 * t), bevel),
        mesh.box((x0 + d / 2, y1 - t / 2, zc), (d, t, z1 - z0 - 2 * t), bevel),
    ]
    if back:
        boards.append(mesh.box((x1 - t / 2, yc, zc), (t, y1 - y0 - 2 * t, z1 - z0 - 2 * t), bevel))
    model.add(link, "frame", boards, style.material, style.body)


def panel_pieces(kind: str, x_min: float, x_max: float, r: Rect, rng: np.random.Generator) -> tuple[list, list]:
    """Pieces of a door or drawer front spanning x in [x_min, x_max] (x_min faces out): (solid, glass).

    `kind`: `flat` (one bevelled slab), `shaker` (slab with raised rails on its face), `glass` (a
    frame of rails around a glass pane).
    """
    t = x_max - x_min
    cx = 0.5 * (x_min + x_max)
    cy, cz = 0.5 * (r.y0 + r.y1), 0.5 * (r.z0 + r.z1)
    bevel = rng.uniform(0.002, 0.35 * t)
    slab = mesh.box((cx, cy, cz), (t, r.width, r.height), bevel)
    if kind == "flat":
        return [slab], []
    rail = min(rng.uniform(0.04, 0.09), 0.25 * r.width, 0.25 * r.height)
    rails = [
        (r.y0 + rail / 2, cz, rail, r.height), (r.y1 - rail / 2, cz, rail, r.height),
        (cy, r.z0 + rail / 2, r.width - 2 * rail, rail), (cy, r.z1 - rail / 2, r.width - 2 * rail, rail),
    ]
    if kind == "shaker":
        raised = 0.3 * t
        return [slab] + [mesh.box((x_min - raised / 2, y, z), (raised, w, h), 0.3 * raised)
                         for y, z, w, h in rails], []
    if kind == "glass":
        solid = [mesh.box((cx, y, z), (t, w, h), bevel) for y, z, w, h in rails]
        pane = mesh.box((cx, cy, cz), (min(0.3 * t, 0.005), r.width - 2 * rail + 0.004, r.height - 2 * rail + 0.004))
        return solid, [pane]
    raise ValueError(f"unknown panel kind {kind!r}; valid: flat, shaker, glass")


HINGE_SIDES = ("left", "right", "top", "bottom")


def leaf_gap(thickness: float, width: float) -> float:
    """Gap a door of this size needs at its free edge: the back corner swings out on a circle of
    radius sqrt(thickness^2 + width^2), past the closed edge by that minus the width (plus 2 mm)."""
    return float(np.hypot(thickness, width) - width) + 0.002


def split_double(r: Rect, thickness: float) -> tuple[Rect, Rect]:
    """The (left, right) leaves of a double door over `r`, with the gap their free edges need."""
    ym = 0.5 * (r.y0 + r.y1)
    half = leaf_gap(thickness, 0.5 * r.width)
    return Rect(ym + half, r.y1, r.z0, r.z1), Rect(r.y0, ym - half, r.z0, r.z1)


def add_door(model: ObjectModel, parent: Link, rng: np.random.Generator, r: Rect, x_front: float,
             hinge: str, thickness: float, handle_style: str | None, style: Style, upper: float,
             semantic: str = "rotation_door", panel: str = "flat", handle_z: float | None = None,
             handle_max_length: float = 0.3) -> Link:
    """A door covering `r` in front of the plane x = `x_front`, hinged on `hinge` side, opening to -x.

    The joint goes 0..`upper` rad. The hinge axis runs along the door's outer face at the hinge
    edge: swinging, no point of the door crosses its closed back plane (it clears the carcass) or
    its hinge-side edge (it clears a jamb or the next door); its free edge overshoots by at most
    `leaf_gap(thickness, width)`.
    """
    if hinge not in HINGE_SIDES:
        raise ValueError(f"unknown hinge side {hinge!r}; valid: {', '.join(HINGE_SIDES)}")
    link = model.add_link(semantic, HINGE)
    x_back = x_front - GAP
    x_face = x_back - thickness
    solid, glass = panel_pieces(panel, x_face, x_back, r, rng)
    model.add(link, "door", solid, style.front_material, style.front)
    model.add(link, "glass", glass, "glass", (0.55, 0.65, 0.72))
    cy, cz = 0.5 * (r.y0 + r.y1), 0.5 * (r.z0 + r.z1)
    # Direction from the hinge edge across the door, and the point on the hinge line.
    edge, panel_dir = {
        "left": ((x_face, r.y1, cz), (0, -1, 0)), "right": ((x_face, r.y0, cz), (0, 1, 0)),
        "top": ((x_face, cy, r.z1), (0, 0, -1)), "bottom": ((x_face, cy, r.z0), (0, 0, 1)),
    }[hinge]
    panel_dir = np.asarray(panel_dir, float)
    axis = np.cross(panel_dir, OPEN_DIR)
    if handle_style is not None:
        span = r.width if hinge in ("left", "right") else r.height
        margin = min(rng.uniform(0.035, 0.07), 0.25 * span)
        free_edge = np.asarray(edge) + span * panel_dir
        anchor = free_edge - margin * panel_dir
        anchor[0] = x_face
        other = r.height if hinge in ("left", "right") else r.width
        max_length = min(handle_max_length, 0.7 * other)
        if hinge in ("left", "right") and handle_z is not None:
            # Keep the whole grip on the door (it must not reach over a neighbouring door).
            reach = 0.5 * max_length + 0.02
            anchor[2] = min(max(handle_z, r.z0 + reach), r.z1 - reach)
        along = -panel_dir if handle_style == "lever" else np.cross(panel_dir, OPEN_DIR)
        pieces, info = make_handle(handle_style, rng, anchor, OPEN_DIR, along, max_length=max_length)
        model.add_handle(link, pieces, info, "metal", style.handle)
    model.add_joint(link, parent, "revolute", edge, axis, 0.0, upper)
    return link


def add_drawer(model: ObjectModel, parent: Link, rng: np.random.Generator, r: Rect, x_front: float,
               depth: float, handle_style: str, style: Style, overlay: float = 0.0,
               face_depth: float | None = None) -> Link:
    """A drawer in opening `r` (front plane x = `x_front`), running `depth` deep, pulled out along -x.
    `face_depth`: how far in front of the carcass its front's face stands (default: the front panel's
    thickness, 1.5-2.5 cm). A drawer under doors takes their thickness, so that its face is flush
    with theirs: recessed under them, its handle had no room for a finger above it."""
    link = model.add_link("drawer", SLIDER)
    tf = rng.uniform(0.015, 0.025)
    x_back = x_front - GAP
    panel_back = x_back if face_depth is None or face_depth <= tf else x_back - face_depth + tf
    x_face = panel_back - tf
    front = r.grow(overlay)
    solid, _ = panel_pieces(str(rng.choice(["flat", "shaker"])), x_face, panel_back, front, rng)
    if panel_back < x_back:  # the front's body fills the depth behind its panel
        solid.append(mesh.box((0.5 * (panel_back + x_back), 0.5 * (front.y0 + front.y1), 0.5 * (front.z0 + front.z1)),
                              (x_back - panel_back, front.width, front.height), 0.002))
    c, ts = 0.006, 0.012  # running clearance and board thickness of the drawer box
    y0, y1, z0 = r.y0 + c, r.y1 - c, r.z0 + c
    z1 = r.z1 - max(c, 0.25 * r.height)
    x1 = x_front + depth
    xm, ym, zm = 0.5 * (x_front + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)
    box = [
        mesh.box((xm, y0 + ts / 2, zm), (depth, ts, z1 - z0), 0.002),
        mesh.box((xm, y1 - ts / 2, zm), (depth, ts, z1 - z0), 0.002),
        mesh.box((xm, ym, z0 + ts / 2), (depth, y1 - y0 - 2 * ts, ts), 0.002),
        mesh.box((x1 - ts / 2, ym, zm), (ts, y1 - y0 - 2 * ts, z1 - z0), 0.002),
    ]
    model.add(link, "drawer", solid + box, style.front_material, style.front)
    centre = np.array([x_face, 0.5 * (r.y0 + r.y1), 0.5 * (r.z0 + r.z1)])
    anchor = centre.copy()
    if handle_style == "edge_pull":
        anchor[2] = front.z1 - 0.012
    pieces, info = make_handle(handle_style, rng, anchor, OPEN_DIR, (0, 1, 0),
                               max_length=0.6 * r.width)
    model.add_handle(link, pieces, info, "metal", style.handle)
    travel = rng.uniform(0.6, 0.85) * depth
    model.add_joint(link, parent, "prismatic", centre, OPEN_DIR, 0.0, travel)
    return link


def door_limit(rng: np.random.Generator) -> float:
    """A door's opening range: 90-120 degrees."""
    return float(rng.uniform(np.radians(90), np.radians(120)))


def lid_limit(rng: np.random.Generator) -> float:
    """A hinged lid's opening range: 90-110 degrees."""
    return float(rng.uniform(np.radians(90), np.radians(110)))


def legs(model: ObjectModel, link: Link, rng: np.random.Generator, x0, x1, y0, y1, z_top: float,
         style: Style, kind: str | None = None) -> str:
    """Four legs under a footprint, from the floor to `z_top`: square (tapered) or round. Returns the kind."""
    kind = kind or str(rng.choice(["square", "round", "tapered"]))
    s = rng.uniform(0.03, 0.06)
    inset = rng.uniform(0.0, 0.03) + s / 2
    pieces = []
    for x in (x0 + inset, x1 - inset):
        for y in (y0 + inset, y1 - inset):
            if kind == "round":
                pieces.append(mesh.cylinder((x, y, 0.0), (x, y, z_top), s / 2, bevel=0.004, segments=16))
            elif kind == "square":
                pieces.append(mesh.box((x, y, z_top / 2), (s, s, z_top), bevel=0.004))
            else:
                pieces.append(mesh.loft([mesh.rect_ring((x, y, 0.0), 0.55 * s, 0.55 * s),
                                         mesh.rect_ring((x, y, z_top), s, s)]))
    model.add(link, "leg", pieces, style.material, style.body)
    return kind

