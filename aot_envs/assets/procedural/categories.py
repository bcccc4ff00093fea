"""One generator per category: `GENERATORS[category](rng, seed) -> ObjectModel`.

Each draws proportions, part styles and placements from `rng` around the category's real-world
size (`aot_envs.tasks.CATEGORY_SIZE_M`, largest side within about ±22%), and records the style
choices in `model.styles`. Conventions: see `model.py` (z-up, on z = 0, front facing -x).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ...tasks import CATEGORY_SIZE_M
from . import mesh
from .furniture import (OPEN_DIR, Rect, Style, add_door, add_drawer, carcass, door_limit, leaf_gap, legs,
                        lid_limit, panel_pieces, pick_style, split_double)
from .mesh import EX, EY, EZ
from .model import FREE, HEAVY, HINGE, SLIDER, STATIC, HandleInfo, ObjectModel
from .parts import HANDLE_STYLES, PULL_STYLES, make_handle

Generator = Callable[[np.random.Generator, int], ObjectModel]
SIZE_SPREAD = 0.22
"""Largest side = category size x U(1 - SIZE_SPREAD, 1 + SIZE_SPREAD)."""
METAL = (0.72, 0.73, 0.75)
DARK = (0.15, 0.15, 0.16)


def _size(category: str, rng: np.random.Generator) -> float:
    return CATEGORY_SIZE_M[category] * rng.uniform(1 - SIZE_SPREAD, 1 + SIZE_SPREAD)


def _pick(rng: np.random.Generator, options) -> str:
    return str(options[int(rng.integers(len(options)))])


def _knobs_and_buttons(model: ObjectModel, rng, x_face: float, y0, y1, z0, z1, horizontal: bool) -> None:
    """Fixed controls on a body panel (distractors): 1-3 knobs and a few buttons in a row."""
    count = int(rng.integers(1, 4))
    pieces = []
    for k in range(count):
        f = (k + 0.5) / count
        y = y0 + f * (y1 - y0) if horizontal else 0.5 * (y0 + y1)
        z = 0.5 * (z0 + z1) if horizontal else z1 - f * (z1 - z0)
        r = min(rng.uniform(0.012, 0.025), 0.4 * min(abs(y1 - y0), abs(z1 - z0)))
        pieces.append(mesh.lathe((x_face, y, z), OPEN_DIR, [(r, 0), (r, 0.6 * rng.uniform(0.01, 0.02)), (0.8 * r, 0.015)]))
    model.add(model.body, "knob", pieces, "plastic", DARK)
    if rng.random() < 0.6:
        b = [mesh.box((x_face - 0.003, y, z), (0.006, 0.012, 0.008), 0.001)
             for y, z in zip(np.linspace(y0 + 0.01, y1 - 0.01, 3), np.full(3, z0 + 0.012))]
        model.add(model.body, "button", b, "plastic", (0.85, 0.85, 0.85))


# --- furniture --------------------------------------------------------------------------------

def _cabinet_front(model: ObjectModel, rng, style: Style, x_front: float, depth: float, y0: float, y1: float,
                   z0: float, z1: float, t: float, columns: list[list[str]], door_handle: str,
                   drawer_handle: str, door_thickness: float = 0.018) -> None:
    """Fill the front opening [y0, y1] x [z0, z1] of a carcass with columns of cells.

    `columns` lists cells per column from the bottom up: `door`, `double`, `drawer`, `flap`.
    Adds dividers between cells (distractors) and the doors and drawers.
    """
    width = (y1 - y0 - t * (len(columns) - 1)) / len(columns)
    dividers = []
    for c, cells in enumerate(columns):
        cy1 = y1 - c * (width + t)          # left column first (left = +y)
        cy0 = cy1 - width
        if c > 0:
            dividers.append(mesh.box((x_front + depth / 2, cy1 + t / 2, 0.5 * (z0 + z1)), (depth, t, z1 - z0), 0.002))
        weights = np.array([rng.uniform(1.6, 2.6) if k in ("door", "double", "flap") else rng.uniform(0.7, 1.1)
                            for k in cells])
        heights = (z1 - z0 - t * (len(cells) - 1)) * weights / weights.sum()
        z = z0
        for k, (kind, h) in enumerate(zip(cells, heights)):
            if k > 0:
                dividers.append(mesh.box((x_front + depth / 2, 0.5 * (cy0 + cy1), z - t / 2), (depth, cy1 - cy0, t), 0.002))
            r = Rect(cy0, cy1, z, z + h).grow(0.45 * t - 0.002)
            if kind == "drawer":
                add_drawer(model, model.body, rng, Rect(cy0, cy1, z, z + h), x_front, depth - 0.03,
                           drawer_handle, style, overlay=0.45 * t - 0.002)
            elif kind == "flap":
                add_door(model, model.body, rng, r, x_front, "top", door_thickness, drawer_handle, style,
                         door_limit(rng), panel=_pick(rng, ("flat", "shaker")))
            elif kind == "double":
                panel = _pick(rng, ("flat", "shaker", "glass"))
                for rr, side in zip(split_double(r, door_thickness), ("left", "right")):
                    add_door(model, model.body, rng, rr, x_front, side, door_thickness, door_handle, style,
                             door_limit(rng), panel=panel)
            else:
                side = "left" if (c == 0 and len(columns) > 1) else "right" if c == len(columns) - 1 and len(columns) > 1 else _pick(rng, ("left", "right"))
                add_door(model, model.body, rng, r, x_front, side, door_thickness, door_handle, style,
                         door_limit(rng), panel=_pick(rng, ("flat", "shaker", "glass")))
            z += h + t
    model.add(model.body, "frame", dividers, style.material, style.body)


def _furniture_columns(rng, layout: str, n_cols: int, col_width: float) -> list[list[str]]:
    door = "double" if col_width > 0.55 else "door"
    cols = []
    for _ in range(n_cols):
        if layout == "doors":
            cols.append([door])
        elif layout == "drawers":
            cols.append(["drawer"] * int(rng.integers(2, 5)))
        elif layout == "drawers_over_doors":
            cols.append([door] + ["drawer"] * int(rng.integers(1, 3)))
        else:  # "flap": drawers under a top-hinged flap door
            cols.append(["drawer"] * int(rng.integers(1, 3)) + ["flap"])
    if layout == "mixed_columns":
        cols = [["drawer"] * int(rng.integers(2, 5)), ["door"]] + [["door"]] * (n_cols - 2)
    return cols


def storage_furniture(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("StorageFurniture", seed, "furniture_body", HEAVY)
    style = pick_style(rng)
    s = _size("StorageFurniture", rng)
    tall = rng.random() < 0.5
    H = s if tall else s * rng.uniform(0.45, 0.95)
    W = s * rng.uniform(0.4, 0.95) if tall else s
    D = min(rng.uniform(0.35, 0.6), 0.9 * max(H, W))
    t = rng.uniform(0.015, 0.025)
    base = _pick(rng, ("plinth", "legs", "none"))
    z_base = {"plinth": rng.uniform(0.04, 0.1), "legs": rng.uniform(0.08, 0.2), "none": 0.0}[base]
    x0, x1 = -D / 2, D / 2
    carcass(model, model.body, x0, x1, -W / 2, W / 2, z_base, H, t, style)
    if base == "plinth":
        model.add(model.body, "plinth", [mesh.box((0.02, 0, z_base / 2), (D - 0.04, W - 0.04, z_base), 0.004)], style.material, style.body)
    elif base == "legs":
        legs(model, model.body, rng, x0, x1, -W / 2, W / 2, z_base, style)
    n_cols = 1 if W < 0.55 else int(rng.integers(1, 4 if W > 0.9 else 3))
    layout = _pick(rng, ("doors", "drawers", "drawers_over_doors", "flap") + (("mixed_columns",) if n_cols >= 2 else ()))
    col_width = (W - 2 * t) / n_cols
    cols = _furniture_columns(rng, layout, n_cols, col_width)
    door_handle = _pick(rng, ("bar", "d_shaped", "knob", "edge_pull", "ring", "lever"))
    drawer_handle = _pick(rng, PULL_STYLES)
    _cabinet_front(model, rng, style, x0, D - t, -W / 2 + t, W / 2 - t, z_base + t, H - t, t, cols,
                   door_handle, drawer_handle)
    model.styles.update(layout=layout, base=base, door_handle=door_handle, drawer_handle=drawer_handle)
    return model


def table(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Table", seed, "furniture_body", HEAVY)
    style = pick_style(rng)
    W = _size("Table", rng)
    D = W * rng.uniform(0.5, 0.8)
    H = min(rng.uniform(0.68, 0.8), 0.95 * W)
    top_t = rng.uniform(0.025, 0.05)
    over = rng.uniform(0.0, 0.04)
    model.add(model.body, "tabletop", [mesh.box((0, 0, H - top_t / 2), (D, W, top_t), rng.uniform(0.003, 0.012))],
              style.material, style.body)
    t = rng.uniform(0.015, 0.022)
    x0, x1, y0, y1 = -D / 2 + over, D / 2 - over, -W / 2 + over, W / 2 - over
    z_top = H - top_t
    layout = str(rng.choice(["apron_drawers", "pedestal_doors", "pedestal_mixed"], p=[0.2, 0.45, 0.35]))
    door_handle = _pick(rng, ("bar", "d_shaped", "knob", "edge_pull", "ring"))
    drawer_handle = _pick(rng, PULL_STYLES)
    leg_kind = None
    if layout == "apron_drawers":
        leg_kind = legs(model, model.body, rng, x0, x1, y0, y1, z_top, style)
        dh = rng.uniform(0.1, 0.16)
        n = int(rng.integers(1, 4))
        leg = 0.06
        carcass(model, model.body, x0, x1, y0 + leg, y1 - leg, z_top - dh, z_top, t, style)
        _cabinet_front(model, rng, style, x0, x1 - x0 - t, y0 + leg + t, y1 - leg - t, z_top - dh + t, z_top - t,
                       t, [["drawer"]] * n, door_handle, drawer_handle)
    else:
        pw = min(rng.uniform(0.3, 0.5), 0.55 * (y1 - y0))
        left = rng.random() < 0.5
        py0, py1 = (y1 - pw, y1) if left else (y0, y0 + pw)
        plinth = rng.uniform(0.0, 0.06)
        carcass(model, model.body, x0, x1, py0, py1, plinth, z_top, t, style)
        if plinth > 0:
            model.add(model.body, "plinth", [mesh.box((0.5 * (x0 + x1) + 0.02, 0.5 * (py0 + py1), plinth / 2),
                                                      (x1 - x0 - 0.04, pw - 0.04, plinth), 0.003)], style.material, style.body)
        # Legs (or a second panel) hold the free end of the top.
        ly0, ly1 = (y0, y0 + 0.06) if left else (y1 - 0.06, y1)
        s_leg = rng.uniform(0.035, 0.06)
        model.add(model.body, "leg", [mesh.box((x, 0.5 * (ly0 + ly1), z_top / 2), (s_leg, s_leg, z_top), 0.004)
                                      for x in (x0 + s_leg, x1 - s_leg)], style.material, style.body)
        mixed = (("door", "drawer"), ("drawer", "door", "drawer"), ("door", "drawer", "drawer"))
        cells = ["door"] if layout == "pedestal_doors" else mixed[int(rng.integers(len(mixed)))]
        if layout == "pedestal_doors":
            cells = (["door"], ["door", "door"], ["double"])[int(rng.integers(3))]
        _cabinet_front(model, rng, style, x0, x1 - x0 - t, py0 + t, py1 - t, plinth + t, z_top - t, t,
                       [list(cells)], door_handle, drawer_handle)
    model.styles.update(layout=layout, door_handle=door_handle, drawer_handle=drawer_handle, legs=str(leg_kind))
    return model


def _box_appliance(model: ObjectModel, style: Style, W, D, H, t, z0=0.0) -> tuple[float, float]:
    """A closed appliance shell (5 boards + a front board); returns the front plane and the body depth."""
    carcass(model, model.body, -D / 2, D / 2, -W / 2, W / 2, z0, H, t, style, bevel=min(0.012, 0.4 * t))
    return -D / 2, D


def microwave(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Microwave", seed, "microwave_body", FREE)
    style = pick_style(rng, "shell", "shell")
    W = _size("Microwave", rng)
    H, D = W * rng.uniform(0.5, 0.65), W * rng.uniform(0.65, 0.85)
    t = rng.uniform(0.012, 0.02)
    foot = rng.uniform(0.008, 0.015)
    model.add(model.body, "foot", [mesh.cylinder((x, y, 0), (x, y, foot), 0.012) for x in (-D / 2 + 0.05, D / 2 - 0.05)
                                   for y in (-W / 2 + 0.05, W / 2 - 0.05)], "plastic", DARK)
    x_front, _ = _box_appliance(model, style, W, D, H, t, foot)
    panel_w = W * rng.uniform(0.2, 0.3)
    right = rng.random() < 0.8  # controls on the right, door hinged left
    py0, py1 = (-W / 2, -W / 2 + panel_w) if right else (W / 2 - panel_w, W / 2)
    model.add(model.body, "control_panel", [mesh.box((x_front - 0.004, 0.5 * (py0 + py1), 0.5 * (foot + H)), (0.008, panel_w - 0.004, H - foot - 0.004), 0.002)],
              "plastic", DARK if rng.random() < 0.5 else style.body)
    _knobs_and_buttons(model, rng, x_front - 0.008, py0 + 0.02, py1 - 0.02, foot + 0.05, H - 0.05, horizontal=False)
    model.add(model.body, "tray", [mesh.cylinder((0, 0, foot + t), (0, 0, foot + t + 0.006), 0.35 * min(W - panel_w, D))],
              "glass", (0.8, 0.85, 0.85))
    dy0, dy1 = (py1 + 0.003, W / 2) if right else (-W / 2, py0 - 0.003)
    handle = _pick(rng, ("bar", "d_shaped", "edge_pull"))
    add_door(model, model.body, rng, Rect(dy0, dy1, foot + 0.003, H), x_front, "left" if right else "right",
             rng.uniform(0.025, 0.04), handle, style, door_limit(rng), semantic="door", panel="glass",
             handle_max_length=0.8 * (H - foot))
    model.styles.update(handle=handle, hinge="left" if right else "right")
    return model


def refrigerator(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Refrigerator", seed, "refrigerator_body", HEAVY)
    style = pick_style(rng, "shell", "shell")
    H = _size("Refrigerator", rng)
    W, D = H * rng.uniform(0.38, 0.55), H * rng.uniform(0.36, 0.46)
    t = rng.uniform(0.03, 0.05)
    grille = rng.uniform(0.04, 0.1)
    x_front, _ = _box_appliance(model, style, W, D, H, t, grille)
    model.add(model.body, "grille", [mesh.box((x_front + 0.03, 0, grille / 2), (0.06, W - 0.02, grille), 0.004)], "plastic", DARK)
    layout = _pick(rng, ("single", "top_freezer", "bottom_freezer", "side_by_side", "french"))
    handle = _pick(rng, ("bar", "d_shaped", "edge_pull"))
    thick = rng.uniform(0.045, 0.075)
    z0, z1, y0, y1 = grille + 0.004, H, -W / 2, W / 2
    split = z0 + (z1 - z0) * (rng.uniform(0.6, 0.72) if layout == "top_freezer" else rng.uniform(0.28, 0.38))
    side = _pick(rng, ("left", "right"))

    def door(r: Rect, hinge: str) -> None:
        add_door(model, model.body, rng, r, x_front, hinge, thick, handle, style, door_limit(rng), semantic="door",
                 handle_z=1.0, handle_max_length=min(0.6, 0.6 * r.height))

    if layout == "single":
        door(Rect(y0, y1, z0, z1), side)
    elif layout in ("top_freezer", "bottom_freezer"):
        door(Rect(y0, y1, z0, split - 0.003), side)
        door(Rect(y0, y1, split + 0.003, z1), side)
    elif layout == "side_by_side":
        ym = y0 + (y1 - y0) * rng.uniform(0.4, 0.6)
        gap = leaf_gap(thick, 0.6 * W)
        door(Rect(ym + gap, y1, z0, z1), "left")
        door(Rect(y0, ym - gap, z0, z1), "right")
    else:  # french doors over a freezer drawer
        # The front overlays the carcass by t - 4 mm on every side: keep its top edge below the doors.
        add_drawer(model, model.body, rng, Rect(y0 + t, y1 - t, z0 + t, split - 0.003 - t), x_front, D - 2 * t - 0.02,
                   _pick(rng, ("bar", "edge_pull")), style, overlay=t - 0.004, face_depth=thick)
        for r, side in zip(split_double(Rect(y0, y1, split + 0.003, z1), thick), ("left", "right")):
            door(r, side)
    model.styles.update(layout=layout, handle=handle)
    return model


def safe(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Safe", seed, "safe_body", HEAVY)
    style = Style((0.22, 0.24, 0.26), (0.25, 0.27, 0.3), (0.8, 0.8, 0.82), "safe", "safe")
    if rng.random() < 0.5:
        style = Style((0.55, 0.1, 0.1), (0.6, 0.12, 0.12), (0.85, 0.75, 0.4), "safe", "safe")
    s = _size("Safe", rng)
    H, W = (s, s * rng.uniform(0.7, 1.0)) if rng.random() < 0.6 else (s * rng.uniform(0.7, 1.0), s)
    D = s * rng.uniform(0.7, 0.95)
    t = rng.uniform(0.03, 0.05)
    foot = rng.uniform(0.0, 0.03)
    foot = foot if foot > 0.005 else 0.0  # no feet: the body stands on the floor
    if foot > 0:
        model.add(model.body, "foot", [mesh.box((x, y, foot / 2), (0.05, 0.05, foot), 0.004)
                                       for x in (-D / 2 + 0.04, D / 2 - 0.04) for y in (-W / 2 + 0.04, W / 2 - 0.04)], "metal", DARK)
    x_front = -D / 2
    carcass(model, model.body, x_front, D / 2, -W / 2, W / 2, foot, foot + H - 0.0, t, style, bevel=0.008)
    hinge = _pick(rng, ("left", "right"))
    handle = _pick(rng, ("lever", "cross", "bar", "knob"))
    shrink = rng.uniform(0.0, 0.6) * t
    r = Rect(-W / 2 + shrink, W / 2 - shrink, foot + shrink, foot + H - shrink)
    thick = rng.uniform(0.04, 0.07)
    door = add_door(model, model.body, rng, r, x_front, hinge, thick, handle, style, door_limit(rng),
                    semantic="door", panel="flat")
    # A dial or keypad in the middle of the door (fixed on the door link: a distractor).
    x_face = x_front - 0.002 - thick
    yd = 0.5 * (r.y0 + r.y1)
    zd = foot + H * rng.uniform(0.55, 0.7)
    if rng.random() < 0.6:
        dial = mesh.lathe((x_face, yd, zd), OPEN_DIR, [(0.04, 0), (0.04, 0.006), (0.032, 0.018), (0.02, 0.024)], segments=28)
        model.add(door, "dial", [dial], "metal", style.handle)
        kind = "dial"
    else:
        model.add(door, "keypad", [mesh.box((x_face - 0.006, yd, zd), (0.012, 0.07, 0.09), 0.003)], "plastic", DARK)
        kind = "keypad"
    model.styles.update(handle=handle, hinge=hinge, lock=kind)
    return model


def washing_machine(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("WashingMachine", seed, "washing_machine_body", HEAVY)
    style = Style((0.95, 0.95, 0.95), (0.8, 0.82, 0.84), (0.6, 0.62, 0.65), "shell", "shell")
    H = _size("WashingMachine", rng)
    W, D = H * rng.uniform(0.68, 0.8), H * rng.uniform(0.62, 0.78)
    x_front = -D / 2
    model.add(model.body, "cabinet", [mesh.box((0, 0, H / 2), (D, W, H), rng.uniform(0.005, 0.02))], "shell", style.body)
    strip = H * rng.uniform(0.12, 0.18)
    model.add(model.body, "control_panel", [mesh.box((x_front - 0.006, 0, H - strip / 2), (0.012, W - 0.01, strip - 0.01), 0.003)], "plastic", (0.85, 0.86, 0.88))
    _knobs_and_buttons(model, rng, x_front - 0.012, -W / 2 + 0.05, W / 2 - 0.05, H - strip + 0.01, H - 0.01, horizontal=True)
    R = min(W * rng.uniform(0.3, 0.38), 0.4 * (H - strip))
    cz = (H - strip) * rng.uniform(0.48, 0.55)
    hinge = _pick(rng, ("left", "right"))
    shape = _pick(rng, ("round", "rounded_square"))
    thick = rng.uniform(0.04, 0.07)
    link = model.add_link("door", HINGE)
    xb = x_front - 0.004
    gasket = mesh.torus((x_front - 0.002, 0, cz), EX, 0.85 * R, 0.012, sectors=20)
    model.add(model.body, "gasket", gasket, "plastic", DARK)
    if shape == "round":
        ring = mesh.lathe((xb, 0, cz), OPEN_DIR, [(R, 0), (R, 0.6 * thick), (0.82 * R, thick)], segments=32)
    else:
        ring = mesh.box((xb - thick / 2, 0, cz), (thick, 2 * R, 2 * R), 0.25 * R)
    glass = mesh.lathe((xb - thick, 0, cz), OPEN_DIR, [(0.7 * R, 0), (0.5 * R, 0.015), (0.2 * R, 0.02)], segments=24)
    model.add(link, "door", [ring], "shell", style.front)
    model.add(link, "glass", [glass], "glass", (0.45, 0.55, 0.62))
    sgn = 1.0 if hinge == "left" else -1.0     # left hinge: hinge at +y, handle at -y
    handle = _pick(rng, ("bar", "edge_pull", "d_shaped", "lever"))
    anchor = np.array([xb - 0.6 * thick, -sgn * 0.8 * R, cz])
    along = EY * sgn if handle == "lever" else EZ
    pieces, info = make_handle(handle, rng, anchor, OPEN_DIR, along, max_length=0.9 * R)
    model.add_handle(link, pieces, info, "metal", style.handle)
    edge = np.array([xb, sgn * R, cz])
    model.add_joint(link, model.body, "revolute", edge, np.cross((0, -sgn, 0), OPEN_DIR), 0.0, door_limit(rng))
    model.styles.update(door=shape, hinge=hinge, handle=handle)
    return model


def door(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Door", seed, "door_frame", STATIC)
    style = pick_style(rng, "wood", "shell")
    H = _size("Door", rng)
    double = rng.random() < 0.35
    W = H * (rng.uniform(0.55, 0.85) if double else rng.uniform(0.38, 0.5))
    fw, fd = rng.uniform(0.04, 0.08), rng.uniform(0.08, 0.14)
    frame = [mesh.box((0, y, H / 2), (fd, fw, H), 0.004) for y in (-W / 2 + fw / 2, W / 2 - fw / 2)]
    frame.append(mesh.box((0, 0, H - fw / 2), (fd, W - 2 * fw, fw), 0.004))
    model.add(model.body, "door_frame", frame, "wood", style.body)
    thick = rng.uniform(0.035, 0.05)
    handle = _pick(rng, ("lever", "knob", "bar", "d_shaped"))
    panel = _pick(rng, ("flat", "shaker", "glass"))
    opening = Rect(-W / 2 + fw + 0.003, W / 2 - fw - 0.003, 0.01, H - fw - 0.003)
    x_front = -fd / 2 + thick + 0.002     # doors sit inside the frame, flush with its front
    z_handle = rng.uniform(0.9, 1.05) * H / 2.0
    if double:
        for r, side in zip(split_double(opening, thick), ("left", "right")):
            add_door(model, model.body, rng, r, x_front, side, thick, handle, style, door_limit(rng),
                     panel=panel, handle_z=z_handle)
    else:
        hinge = _pick(rng, ("left", "right"))
        add_door(model, model.body, rng, opening, x_front, hinge, thick, handle, style, door_limit(rng),
                 panel=panel, handle_z=z_handle)
    model.styles.update(leaves="double" if double else "single", handle=handle, panel=panel)
    return model


# --- containers with lids ---------------------------------------------------------------------

def _open_box(model: ObjectModel, style_color, material: str, W, D, H, t, z0=0.0, taper=0.0) -> None:
    """Bottom and four walls of an open-top box of outer size D x W x H (walls may lean out by `taper`)."""
    b = 0.3 * t
    walls = [mesh.box((0, 0, z0 + t / 2), (D - 2 * taper, W - 2 * taper, t), b)]
    for sx in (-1, 1):
        walls.append(mesh.loft([mesh.rect_ring((sx * (D / 2 - taper - t / 2), 0, z0 + t), t, W - 2 * taper),
                                mesh.rect_ring((sx * (D / 2 - t / 2), 0, z0 + H), t, W)]))
    for sy in (-1, 1):
        walls.append(mesh.loft([mesh.rect_ring((0, sy * (W / 2 - taper - t / 2), z0 + t), D - 2 * taper - 2 * t, t),
                                mesh.rect_ring((0, sy * (W / 2 - t / 2), z0 + H), D - 2 * t, t)]))
    model.add(model.body, "body", walls, material, style_color)


def _lid_pull(model: ObjectModel, link, rng, anchor, normal, along, color, styles=("knob", "edge_pull", "ring", "bar", "d_shaped"),
              max_length=0.15) -> str:
    style = _pick(rng, styles)
    pieces, info = make_handle(style, rng, anchor, normal, along, max_length=max_length)
    model.add_handle(link, pieces, info, "metal", color)
    return style


def box(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Box", seed, "box_body", FREE)
    style = pick_style(rng)
    W = _size("Box", rng)
    D, H = W * rng.uniform(0.55, 0.85), W * rng.uniform(0.35, 0.8)
    t = rng.uniform(0.006, 0.015)
    _open_box(model, style.body, "wood", W, D, H, t)
    kind = _pick(rng, ("flat", "skirted", "chest", "flaps"))
    lt = rng.uniform(0.008, 0.02)
    handle = "none"
    if kind == "flaps":
        for sy in (-1, 1):  # two flaps hinged on the side walls' top edges
            link = model.add_link("lid", HINGE)
            w = W / 2 - 0.002
            piece = mesh.box((0, sy * (W / 2 - w / 2), H + 0.001 + lt / 2), (D, w, lt), 0.3 * lt)
            model.add(link, "lid", [piece], "wood", style.front)
            handle = _lid_pull(model, link, rng, (0, sy * (0.004 + 0.15 * w), H + 0.001 + lt), EZ, EX, style.handle,
                               styles=("knob", "ring", "edge_pull"))
            # Panel runs from the hinge (+-W/2) towards the middle; it opens upwards.
            axis = np.cross((0, -sy, 0), EZ)
            model.add_joint(link, model.body, "revolute", (0, sy * W / 2, H + 0.001), axis, 0.0, lid_limit(rng))
    else:
        link = model.add_link("lid", HINGE)
        over = rng.uniform(0.0, 0.015)
        xl0, xl1 = -D / 2 - over, D / 2 + over
        zl = H + 0.001
        if kind == "chest":
            rise = rng.uniform(0.25, 0.45) * D
            arc = [(xc, zl + rise * np.sqrt(max(0.0, 1 - (2 * xc / (D + 2 * over)) ** 2)))
                   for xc in np.linspace(xl0, xl1, 13)]
            lid = [mesh.loft([[(x, y, z) for x, z in arc] for y in (-W / 2 - over, W / 2 + over)])]
            a, phi = 0.5 * (xl1 - xl0), np.radians(rng.uniform(15, 30))
            anchor = (-a * np.cos(phi) + 0.003, 0, zl + rise * np.sin(phi))
            normal = (-np.cos(phi) / a, 0, np.sin(phi) / rise)
        else:
            lid = [mesh.box((0, 0, zl + lt / 2), (xl1 - xl0, W + 2 * over, lt), 0.3 * lt)]
            if kind == "skirted":
                sk = rng.uniform(0.02, 0.05)
                lid += [mesh.box((sx * (D / 2 + over + 0.004), 0, zl + lt - sk / 2), (0.006, W + 2 * over + 0.014, sk), 0.002)
                        for sx in (-1, 1)]
                lid += [mesh.box((0, sy * (W / 2 + over + 0.004), zl + lt - sk / 2), (D + 2 * over, 0.006, sk), 0.002)
                        for sy in (-1, 1)]
                xl0 -= 0.007
            anchor, normal = (xl0, 0, zl + lt / 2), (-1, 0, 0)
        model.add(link, "lid", lid, "shell" if kind == "chest" else "wood", style.front)
        if rng.random() < 0.85:
            handle = _lid_pull(model, link, rng, anchor, normal, EY, style.handle)
        # Hinge along the back top edge; the lid runs from it towards -x and opens upwards.
        model.add_joint(link, model.body, "revolute", (D / 2 + over, 0, zl), np.cross(-EX, EZ), 0.0, lid_limit(rng))
    model.styles.update(lid=kind, handle=handle)
    return model


def trash_can(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("TrashCan", seed, "trashcan_body", FREE)
    style = pick_style(rng, "plastic", "plastic")
    H = _size("TrashCan", rng)
    W = H * rng.uniform(0.45, 0.7)
    round_body = rng.random() < 0.5
    t = rng.uniform(0.004, 0.01)
    if round_body:
        r = W / 2
        rb = r * rng.uniform(0.8, 1.0)
        model.add(model.body, "body", mesh.shell_of_revolution((0, 0, 0), [(rb, 0), (r, H)], [(rb - t, t), (r - t, H)], 20),
                  "plastic", style.body)
        model.add(model.body, "bottom", [mesh.cylinder((0, 0, 0), (0, 0, t), rb, segments=24)], "plastic", style.body)
        D = W
    else:
        D = W * rng.uniform(0.7, 1.1)
        _open_box(model, style.body, "plastic", W, D, H, t, taper=rng.uniform(0.0, 0.04) * W)
    pedal = rng.random() < 0.35
    if pedal:
        model.add(model.body, "pedal", [mesh.box((-D / 2 - 0.04, 0, 0.03), (0.08, 0.1, 0.015), 0.004)], "metal", METAL)
    kind = _pick(rng, ("back_hinged", "domed", "side_hinged") + (() if round_body else ("twin",)))
    lt = rng.uniform(0.01, 0.02)
    zl = H + 0.001
    handle = "none"

    def lid_link(y0: float, y1: float, hinge_side: str) -> None:
        nonlocal handle
        link = model.add_link("lid", HINGE)
        cy = 0.5 * (y0 + y1)
        if round_body and kind != "twin":
            prof = [(W / 2 + 0.005, 0), (W / 2 + 0.005, lt)] + ([(0.6 * W / 2, lt + 0.05 * W)] if kind == "domed" else [])
            pieces = [mesh.lathe((0, 0, zl), EZ, prof, segments=28)]
        else:
            pieces = [mesh.box((0, cy, zl + lt / 2), (D + 0.01, y1 - y0, lt), 0.4 * lt)]
            if kind == "domed":
                pieces.append(mesh.loft([mesh.rect_ring((0, cy, zl + lt), D + 0.01, y1 - y0),
                                         mesh.rect_ring((0, cy, zl + lt + 0.06 * W), 0.3 * D, y1 - y0 - 0.02)]))
        model.add(link, "lid", pieces, "shell" if kind == "domed" else "plastic", style.front)
        # A lid always has something to grip (a pedal bin's lid too).
        if hinge_side == "back":
            anchor, normal, along = (-D / 2 - 0.005, cy, zl + lt / 2), -EX, EY
        else:
            anchor, normal, along = (0, y1 - 0.12 * (y1 - y0), zl + lt), EZ, EX
        handle = _lid_pull(model, link, rng, anchor, normal, along, style.handle,
                           styles=("edge_pull", "knob", "bar", "ring"), max_length=0.5 * (y1 - y0))
        if hinge_side == "back":
            model.add_joint(link, model.body, "revolute", (D / 2 + 0.005, cy, zl), np.cross(-EX, EZ), 0.0, lid_limit(rng))
        else:  # hinged on the right side wall (y = -W/2), opening upwards
            model.add_joint(link, model.body, "revolute", (0, y0, zl), np.cross(EY, EZ), 0.0, lid_limit(rng))

    if kind == "twin":
        lid_link(0.002, W / 2 + 0.005, "back")
        lid_link(-W / 2 - 0.005, -0.002, "back")
    elif kind == "side_hinged":
        lid_link(-W / 2 - 0.005, W / 2 + 0.005, "side")
    else:
        lid_link(-W / 2 - 0.005, W / 2 + 0.005, "back")
    model.styles.update(body="round" if round_body else "square", lid=kind, pedal=str(pedal), handle=handle)
    return model


BAIL_FINGER_ROOM_M = 0.015
"""Room between a bucket's bail (its wire or grip sleeve) and its rim, for the fingers that hold the
bail as it swings over."""
BAIL_GRIP_RADIUS_M = (0.01, 0.015)
"""Range of the radius of a bail's grip sleeve (the wire is thinner)."""


def bucket(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Bucket", seed, "bucket_body", FREE)
    style = pick_style(rng, "plastic", "metal")
    s = _size("Bucket", rng)
    H = s * rng.uniform(0.75, 1.0)
    rt = min(s * rng.uniform(0.36, 0.48), 0.5 * s - 0.02)
    rb = rt * rng.uniform(0.7, 0.92)
    t = rng.uniform(0.003, 0.008)
    model.add(model.body, "body", mesh.shell_of_revolution((0, 0, 0), [(rb, 0), (rt, H)], [(rb - t, t), (rt - t, H)], 20),
              "plastic", style.body)
    model.add(model.body, "bottom", [mesh.cylinder((0, 0, 0), (0, 0, t), rb, segments=24)], "plastic", style.body)
    rim = rng.random() < 0.6
    if rim:
        rim_tube = rng.uniform(0.004, 0.007)
        model.add(model.body, "rim", mesh.torus((0, 0, H - 0.004), EZ, rt + 0.002, rim_tube, 24), "plastic", style.body)
    zp = H - rng.uniform(0.015, 0.05)
    r_wall = rt * (1 - (H - zp) / H * (1 - rb / rt))  # the (tapered) wall's radius at the pivot
    shape = _pick(rng, ("semicircle", "tall_arc", "square_bail"))
    wire = rng.uniform(0.0035, 0.006)
    # The body's point farthest from the hinge axis: the rim's outer edge (or the wall's top).
    body_reach = np.hypot(rt + 0.002, H - 0.004 - zp) + rim_tube if rim else np.hypot(rt, H - zp)
    # A real bail swings clear over the rim, with room for fingers around it. Self-collision is off,
    # so a bail drawn through the rim would pass it while the fingers holding it jam on the rim.
    rp = max(r_wall + 0.012, body_reach + BAIL_GRIP_RADIUS_M[1] + BAIL_FINGER_ROOM_M)
    model.add(model.body, "lug", [mesh.cylinder((0, sy * (r_wall - 0.002), zp), (0, sy * (rp + 0.004), zp), 0.012, bevel=0.002)
                                  for sy in (-1, 1)], "plastic", style.body)
    height = rp * (1.0 if shape == "semicircle" else rng.uniform(1.1, 1.35))
    if shape == "square_bail":
        c = rng.uniform(0.25, 0.45) * rp
        path = [(0, -rp, zp)] + list(mesh.arc_points((0, -rp + c, zp + height - c), EY, EZ, c, np.pi, np.pi / 2, 4)) + \
            list(mesh.arc_points((0, rp - c, zp + height - c), EY, EZ, c, np.pi / 2, 0, 4)) + [(0, rp, zp)]
    else:
        a = np.linspace(np.pi, 0, 15)
        path = [(0, rp * np.cos(x), zp + height * np.sin(x)) for x in a]
    upright = mesh.tube(np.asarray(path), wire, segments=10)
    grip = rng.random() < 0.6
    if grip:
        gl = rng.uniform(0.07, 0.11)
        top = zp + height
        upright.append(mesh.cylinder((0, -gl / 2, top), (0, gl / 2, top), rng.uniform(*BAIL_GRIP_RADIUS_M), bevel=0.003))
    link = model.add_link("handle", HINGE)
    rest = np.radians(rng.uniform(95, 115))  # handle at rest lies on the front side (-x)
    pivot = np.array([0.0, 0.0, zp])
    pieces = mesh.rotate_pieces(upright, pivot, EY, -rest)
    clearance = rp - r_wall + wire  # the wire stands this far off the wall at the pivots
    model.add_handle(link, pieces, HandleInfo(shape, 2 * (0.015 if grip else wire), clearance), "metal", METAL)
    upper = min(rest + np.radians(rng.uniform(0, 60)), np.pi)
    model.add_joint(link, model.body, "revolute", pivot, EY, 0.0, upper)
    model.styles.update(handle=shape, grip=str(grip))
    return model


def kitchen_pot(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("KitchenPot", seed, "pot_body", FREE)
    style = pick_style(rng, "steel", "steel")
    s = _size("KitchenPot", rng)
    side = _pick(rng, ("loops", "ears", "none"))
    r = 0.5 * s / (1.0 + (0.35 if side != "none" else 0.0))
    Hb = 2 * r * rng.uniform(0.4, 0.8)
    t = rng.uniform(0.002, 0.004)
    metal = (0.78, 0.79, 0.8)
    model.add(model.body, "body", mesh.shell_of_revolution((0, 0, 0), [(r, 0), (r, Hb)], [(r - t, t), (r - t, Hb)], 24),
              "steel", metal)
    model.add(model.body, "bottom", [mesh.cylinder((0, 0, 0), (0, 0, 0.006), r - 0.002, bevel=0.002, segments=28)], "steel", metal)
    hz = Hb * rng.uniform(0.7, 0.9)
    if side == "loops":
        for sy in (-1, 1):
            pieces, _ = make_handle("d_shaped", rng, (0, sy * r, hz), (0, sy, 0), EX, max_length=0.12)
            model.add(model.body, "side_handle", pieces, "metal", DARK)
    elif side == "ears":
        model.add(model.body, "side_handle", [mesh.box((0, sy * (r + 0.025), hz), (0.08, 0.05, 0.012), 0.005) for sy in (-1, 1)],
                  "plastic", DARK)
    link = model.add_link("lid", SLIDER)
    kind = _pick(rng, ("flat", "glass", "domed"))
    zl = Hb + 0.001
    rl = r + 0.004
    if kind == "flat":
        lid = [mesh.cylinder((0, 0, zl), (0, 0, zl + 0.002), rl, bevel=0.0008, segments=32)]
        top, mat = zl + 0.002, "steel"
    elif kind == "glass":
        lid = [mesh.cylinder((0, 0, zl), (0, 0, zl + 0.004), rl - 0.004, segments=32)]
        model.add(link, "rim", mesh.torus((0, 0, zl + 0.003), EZ, rl - 0.004, 0.003, 24), "metal", metal)
        top, mat = zl + 0.004, "glass"
    else:
        dome = rng.uniform(0.1, 0.25) * r
        lid = [mesh.lathe((0, 0, zl), EZ, [(rl, 0), (rl, 0.004), (0.75 * rl, 0.6 * dome), (0.3 * rl, dome)], segments=32)]
        top, mat = zl + dome, "shell"
    model.add(link, "lid", lid, mat, (0.6, 0.7, 0.75) if mat == "glass" else metal)
    handle = _lid_pull(model, link, rng, (0, 0, top - 0.001), EZ, EY, DARK, styles=("knob", "bar", "d_shaped", "ring"), max_length=0.5 * r)
    model.add_joint(link, model.body, "prismatic", (0, 0, zl), EZ, 0.0, rng.uniform(0.08, 0.18))
    model.styles.update(lid=kind, side_handles=side, handle=handle)
    return model


def kettle(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Kettle", seed, "kettle_body", FREE)
    style = pick_style(rng, "shell", "shell")
    s = _size("Kettle", rng)
    rb = s * rng.uniform(0.26, 0.34)
    hb = s * rng.uniform(0.6, 0.85)
    shape = _pick(rng, ("cylinder", "cone", "round"))
    rt = {"cylinder": rb, "cone": rb * rng.uniform(0.55, 0.75), "round": rb * rng.uniform(0.6, 0.8)}[shape]
    prof = [(rb * 0.92, 0), (rb, 0.03 * hb)]
    if shape == "round":
        prof += [(rb * 1.08, 0.4 * hb), (rb * 0.95, 0.75 * hb)]
    prof += [(rt, 0.97 * hb), (rt * 0.96, hb)]
    color = style.body
    model.add(model.body, "body", [mesh.lathe((0, 0, 0), EZ, prof, segments=28)], "shell", color)
    # Spout (front, -x) and rear grip handle: fixed distractors.
    zs = hb * rng.uniform(0.25, 0.45)
    rs = rng.uniform(0.012, 0.02)
    tip = np.array([-rb - s * rng.uniform(0.12, 0.2), 0.0, hb * rng.uniform(0.75, 0.95)])
    start = np.array([-rb * 0.8, 0.0, zs])
    mid = 0.5 * (start + tip) + np.array([0.01, 0, -0.02])
    spout = [mesh.cylinder(start, mid, rs), mesh.cylinder(mid, tip, 0.7 * rs)]
    model.add(model.body, "spout", spout, "shell", color)
    gz0, gz1 = hb * 0.25, hb * 0.85
    reach = rng.uniform(0.035, 0.055)
    gr = rng.uniform(0.009, 0.014)
    rim_at = lambda z: np.interp(z, [h for _, h in prof], [r for r, _ in prof])
    grip = [(rim_at(gz1) - 0.01, 0, gz1), (rim_at(gz1) + reach, 0, gz1 - 0.01), (rim_at(gz0) + reach, 0, gz0 + 0.01), (rim_at(gz0) - 0.01, 0, gz0)]
    model.add(model.body, "grip", mesh.tube(np.asarray(grip), gr), "plastic", DARK)
    kind = "hinged" if rng.random() < 0.5 else "lifted"
    rl = rt * rng.uniform(0.6, 0.85)
    lt = rng.uniform(0.008, 0.016)
    zl = hb + 0.001
    link = model.add_link("lid", HINGE if kind == "hinged" else SLIDER)
    dome = rng.uniform(0.0, 0.4) * rl
    lid = [mesh.lathe((0, 0, zl), EZ, [(rl, 0), (rl, lt)] + ([(0.5 * rl, lt + dome)] if dome > 0.01 else []), segments=28)]
    model.add(link, "lid", lid, "shell", style.front if rng.random() < 0.5 else DARK)
    top = zl + lt + (dome if dome > 0.01 else 0.0)
    # A kettle lid's grip is a knob (a bar standing 4-6 cm tall would dwarf the lid).
    handle = _lid_pull(model, link, rng, (0, 0, top - 0.002), EZ, EY, DARK, styles=("knob",), max_length=rl)
    if kind == "hinged":  # hinge on the back edge (towards the grip), opening upwards
        model.add_joint(link, model.body, "revolute", (rl, 0, zl), np.cross(-EX, EZ), 0.0, lid_limit(rng))
    else:
        model.add_joint(link, model.body, "prismatic", (0, 0, zl), EZ, 0.0, rng.uniform(0.06, 0.12))
    model.styles.update(body=shape, lid=kind, handle=handle)
    return model


# --- small fixtures ---------------------------------------------------------------------------

def faucet(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Faucet", seed, "faucet_body", STATIC)
    chrome = (0.8, 0.81, 0.83)
    s = _size("Faucet", rng)
    layout = _pick(rng, ("single_lever", "two_handles", "side_lever"))
    spout_kind = _pick(rng, ("gooseneck", "straight"))
    # The gooseneck rises half its reach above the column: keep the largest side near s.
    hc = s * (rng.uniform(0.45, 0.6) if spout_kind == "gooseneck" else rng.uniform(0.7, 0.95))
    reach = s * rng.uniform(0.6, 0.8)
    rc = rng.uniform(0.018, 0.028)
    if layout == "two_handles":
        half = s * rng.uniform(0.22, 0.3)
        base = [mesh.box((0, 0, 0.01), (0.06, 2 * half + 0.06, 0.02), 0.008)]
    else:
        base = [mesh.cylinder((0, 0, 0), (0, 0, 0.015), rc + rng.uniform(0.01, 0.025), bevel=0.005, segments=28)]
    model.add(model.body, "base", base, "metal", chrome)
    model.add(model.body, "column", [mesh.cylinder((0, 0, 0.01), (0, 0, hc), rc, bevel=0.003, segments=24)], "metal", chrome)
    rs = rng.uniform(0.008, 0.013)
    if spout_kind == "gooseneck":
        rad = 0.5 * reach
        path = mesh.arc_points((-rad, 0, hc), EX, EZ, rad, 0, np.pi, 9)
        path = np.concatenate([[(0, 0, hc - 0.02)], path, [(-2 * rad, 0, hc - 0.04)]])
        spout = mesh.tube(path, rs)
    else:
        zs = hc * rng.uniform(0.55, 0.75)
        spout = [mesh.cylinder((0, 0, zs), (-reach, 0, zs - 0.01), rs, bevel=0.002),
                 mesh.cylinder((-reach + 0.005, 0, zs), (-reach + 0.005, 0, zs - 0.035), 0.9 * rs)]
    model.add(model.body, "spout", spout, "metal", chrome)
    turn = lambda: float(rng.uniform(np.radians(80), np.radians(100)))
    handles = []
    if layout == "single_lever":
        link = model.add_link("switch", HINGE)
        cap = mesh.cylinder((0, 0, hc), (0, 0, hc + 0.02), rc * 0.95, bevel=0.004, segments=24)
        arm_len = rng.uniform(0.06, 0.1)
        arm = mesh.box((0.5 * arm_len, 0, hc + 0.028), (arm_len, rng.uniform(0.014, 0.02), rng.uniform(0.01, 0.016)), 0.004)
        model.add(link, "switch", [cap], "metal", chrome)
        model.add_handle(link, [arm], HandleInfo("lever", 0.016, 0.04), "metal", chrome)
        model.add_joint(link, model.body, "revolute", (0, 0, hc), EZ, 0.0, turn())
        handles.append("lever")
    elif layout == "two_handles":
        head = _pick(rng, ("cross", "knob", "lever"))
        for sy in (-1, 1):
            link = model.add_link("switch", HINGE)
            post_top = 0.02 + rng.uniform(0.02, 0.04)
            model.add(link, "switch", [mesh.cylinder((0, sy * half, 0.02), (0, sy * half, post_top), 0.014, bevel=0.003)], "metal", chrome)
            pieces, info = make_handle(head, rng, (0, sy * half, post_top), EZ, (0, sy, 0),
                                       max_length=min(0.08, 2 * (half - rc - 0.015)))
            model.add_handle(link, pieces, info, "metal", chrome)
            model.add_joint(link, model.body, "revolute", (0, sy * half, 0.02), EZ * sy, 0.0, turn())
        handles.append(head)
    else:
        link = model.add_link("switch", HINGE)
        zl = hc * rng.uniform(0.6, 0.85)
        pieces, info = make_handle("lever", rng, (0, rc, zl), EY, (-1, 0, 0.3), max_length=0.1)
        model.add_handle(link, pieces, info, "metal", chrome)
        model.add_joint(link, model.body, "revolute", (0, rc, zl), EY, 0.0, turn())
        handles.append("side_lever")
    model.styles.update(layout=layout, spout=spout_kind, handle=handles[0])
    return model


def switch(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Switch", seed, "switch_frame", FREE)
    s = _size("Switch", rng)
    gangs = int(rng.integers(1, 4))
    Hp = s if gangs < 3 else s * rng.uniform(0.75, 0.95)
    Wp = min(s, Hp * rng.uniform(0.6, 0.75) * (1 + 0.45 * (gangs - 1)))
    tp = rng.uniform(0.006, 0.01)
    color = (0.96, 0.96, 0.94) if rng.random() < 0.7 else (0.2, 0.2, 0.21)
    model.add(model.body, "switch_frame", [mesh.box((-tp / 2, 0, Hp / 2), (tp, Wp, Hp), 0.4 * tp)], "plastic", color)
    kind = _pick(rng, ("rocker", "toggle", "slide", "push"))
    pitch = Wp / gangs
    for g in range(gangs):
        y = -Wp / 2 + (g + 0.5) * pitch
        zc = Hp / 2
        w = min(0.7 * pitch, rng.uniform(0.018, 0.03))
        if kind == "rocker":
            h = Hp * rng.uniform(0.35, 0.55)
            rng_angle = float(rng.uniform(np.radians(20), np.radians(35)))
            link = model.add_link("toggle_button", HINGE)
            bump = rng.uniform(0.008, 0.012)
            piece = mesh.box((-tp - bump / 2, y, zc), (bump, w, h), 0.3 * bump)
            pieces = mesh.rotate_pieces([piece], (-tp, y, zc), EY, -rng_angle / 2)
            model.add(link, "toggle_button", pieces, "plastic", color)
            model.add_joint(link, model.body, "revolute", (-tp, y, zc), EY, 0.0, rng_angle)
        elif kind == "toggle":
            rng_angle = float(rng.uniform(np.radians(25), np.radians(40)))
            model.add(model.body, "boss", [mesh.cylinder((-tp, y, zc), (-tp - 0.006, y, zc), 0.008)], "metal", METAL)
            link = model.add_link("toggle_button", HINGE)
            bat = mesh.cylinder((-tp - 0.004, y, zc), (-tp - rng.uniform(0.015, 0.022), y, zc), rng.uniform(0.003, 0.0045))
            pieces = mesh.rotate_pieces([bat], (-tp - 0.004, y, zc), EY, -rng_angle / 2)
            model.add(link, "toggle_button", pieces, "metal", METAL)
            model.add_joint(link, model.body, "revolute", (-tp - 0.004, y, zc), EY, 0.0, rng_angle)
        elif kind == "slide":
            travel = rng.uniform(0.012, 0.025)
            slot = mesh.box((-tp - 0.0005, y, zc), (0.001, w + 0.006, travel + 0.02))
            model.add(model.body, "slot", [slot], "plastic", DARK)
            link = model.add_link("switch", SLIDER)
            knob = mesh.box((-tp - 0.006, y, zc - travel / 2), (0.012, w, 0.014), 0.003)
            model.add(link, "switch", [knob], "plastic", DARK)
            model.add_joint(link, model.body, "prismatic", (-tp, y, zc - travel / 2), EZ, 0.0, travel)
        else:
            travel = rng.uniform(0.003, 0.006)
            link = model.add_link("button", SLIDER)
            bh = Hp * rng.uniform(0.25, 0.45)
            model.add(link, "button", [mesh.box((-tp - 0.005 - 0.001, y, zc), (0.01, w, bh), 0.003)], "plastic", color)
            model.add_joint(link, model.body, "prismatic", (-tp - 0.001, y, zc), EX, 0.0, travel)
    model.styles.update(kind=kind, gangs=str(gangs))
    return model


def window(rng: np.random.Generator, seed: int) -> ObjectModel:
    model = ObjectModel.create("Window", seed, "window_frame", STATIC)
    style = pick_style(rng, "wood", "wood")
    s = _size("Window", rng)
    W, H = (s, s * rng.uniform(0.6, 1.0)) if rng.random() < 0.5 else (s * rng.uniform(0.6, 1.0), s)
    fw, fd = rng.uniform(0.04, 0.07), rng.uniform(0.08, 0.14)
    frame = [mesh.box((0, y, H / 2), (fd, fw, H), 0.004) for y in (-W / 2 + fw / 2, W / 2 - fw / 2)]
    frame += [mesh.box((0, 0, z), (fd, W - 2 * fw, fw), 0.004) for z in (fw / 2, H - fw / 2)]
    model.add(model.body, "window_frame", frame, "wood", style.body)
    kind = _pick(rng, ("slide_horizontal", "slide_vertical", "casement", "double_casement", "awning"))
    o = Rect(-W / 2 + fw, W / 2 - fw, fw, H - fw)
    st = rng.uniform(0.03, 0.045)
    handle = "none"
    if kind in ("casement", "double_casement", "awning"):
        x_front = -fd / 2 + st + 0.002
        handle = _pick(rng, ("lever", "knob", "bar", "edge_pull"))
        rr = o.grow(-0.003)
        if kind == "casement":
            sides = [(rr, _pick(rng, ("left", "right")))]
        elif kind == "double_casement":
            sides = list(zip(split_double(rr, st), ("left", "right")))
        else:
            # An awning sash over a fixed pane: a full-height top-hung sash would be too heavy to
            # lift with a gripper's pull (real ones have a crank).
            zt = rr.z0 + rr.height * rng.uniform(0.35, 0.55)
            solid, glass = panel_pieces("glass", -fd / 2 + 0.01, -fd / 2 + 0.01 + st, Rect(rr.y0, rr.y1, rr.z0, zt - 0.003), rng)
            model.add(model.body, "fixed_sash", solid, "wood", style.body)
            model.add(model.body, "glass", glass, "glass", (0.55, 0.65, 0.72))
            sides = [(Rect(rr.y0, rr.y1, zt + 0.003, rr.z1), "top")]
        for r, side in sides:
            upper = float(rng.uniform(np.radians(60), np.radians(90))) if side == "top" else door_limit(rng) * 0.85
            add_door(model, model.body, rng, r, x_front, side, st, handle, style, upper, semantic="window", panel="glass",
                     handle_max_length=0.2)
    else:
        # Two sashes in parallel tracks: the inner one (front, -x) slides, the outer one is fixed.
        horizontal = kind == "slide_horizontal"
        if horizontal:
            ym = 0.5 * (o.y0 + o.y1)
            moving, fixed = Rect(ym - 0.02, o.y1, o.z0, o.z1), Rect(o.y0, ym + 0.02, o.z0, o.z1)
        else:
            zm = 0.5 * (o.z0 + o.z1)
            moving, fixed = Rect(o.y0, o.y1, o.z0, zm + 0.02), Rect(o.y0, o.y1, zm - 0.02, o.z1)
        x_out = -0.002
        solid, glass = panel_pieces("glass", x_out, x_out + st, fixed, rng)
        model.add(model.body, "fixed_sash", solid, "wood", style.front)
        model.add(model.body, "glass", glass, "glass", (0.55, 0.65, 0.72))
        link = model.add_link("window", SLIDER)
        x_in = x_out - 0.004
        solid, glass = panel_pieces("glass", x_in - st, x_in, moving, rng)
        model.add(link, "window", solid, "wood" if horizontal else "shell", style.front)
        model.add(link, "glass", glass, "glass" if horizontal else "balanced_glass", (0.55, 0.65, 0.72))
        handle = _pick(rng, ("edge_pull", "bar", "knob"))
        if horizontal:
            anchor, along = (x_in - st, moving.y1 - 0.03, 0.5 * (moving.z0 + moving.z1)), EZ
            axis, travel = -EY, 0.8 * (moving.width - 0.04)
        else:
            anchor, along = (x_in - st, 0.5 * (moving.y0 + moving.y1), moving.z0 + 0.04), EY
            axis, travel = EZ, 0.8 * (moving.height - 0.04)
        pieces, info = make_handle(handle, rng, anchor, OPEN_DIR, along, max_length=0.15)
        model.add_handle(link, pieces, info, "metal", style.handle)
        model.add_joint(link, model.body, "prismatic", (x_in, 0.5 * (moving.y0 + moving.y1), moving.z0), axis, 0.0, travel)
    model.styles.update(kind=kind, handle=handle)
    return model


GENERATORS: dict[str, Generator] = {
    "Box": box,
    "Bucket": bucket,
    "Door": door,
    "Faucet": faucet,
    "Kettle": kettle,
    "KitchenPot": kitchen_pot,
    "Microwave": microwave,
    "Refrigerator": refrigerator,
    "Safe": safe,
    "StorageFurniture": storage_furniture,
    "Switch": switch,
    "Table": table,
    "TrashCan": trash_can,
    "WashingMachine": washing_machine,
    "Window": window,
}
