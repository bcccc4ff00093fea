"""Handle styles: bar, D-shaped, knob, edge pull (a recessed-style finger pull), ring, lever, cross.

Every handle is built in a local frame given by the caller: `anchor` on the surface, the outward
surface `normal`, and `along`, the direction of the grip's long side. All sizes are drawn so a
Panda gripper (8 cm opening) can close across the grip: grip thickness 1-3 cm, standing 3-7 cm
out of the surface (knobs and switch-sized pulls a little less) so the fingers can wrap it.
"""

from __future__ import annotations

import numpy as np

from . import mesh
from .mesh import Piece
from .model import HandleInfo

HANDLE_STYLES = ("bar", "d_shaped", "knob", "edge_pull", "ring", "lever", "cross")
PULL_STYLES = ("bar", "d_shaped", "knob", "edge_pull", "ring")
"""Styles for drawers and lids (a lever or cross on a drawer is not a thing)."""


def _frame(normal, along) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.asarray(along, float)
    u = u - np.dot(u, n) * n
    u /= np.linalg.norm(u)
    return n, u, np.cross(n, u)


def make_handle(style: str, rng: np.random.Generator, anchor, normal, along,
                max_length: float = 0.3) -> tuple[list[Piece], HandleInfo]:
    """Convex pieces of a handle of `style` and what a gripper meets on it.

    `max_length` caps the grip's extent along `along` (a handle must fit on its panel).
    """
    p = np.asarray(anchor, float)
    n, u, v = _frame(normal, along)
    if style == "bar":
        r = rng.uniform(0.006, 0.013)
        length = min(max_length, rng.uniform(0.10, 0.32))
        out = rng.uniform(0.035, 0.055)
        feet = 0.5 * length - rng.uniform(0.0, 0.25) * 0.5 * length
        pieces = [mesh.cylinder(p - 0.5 * length * u + out * n, p + 0.5 * length * u + out * n, r, bevel=0.4 * r)]
        for s in (-1, 1):
            pieces.append(mesh.cylinder(p + s * feet * u - 0.002 * n, p + s * feet * u + out * n, 0.75 * r, segments=12))
        return pieces, HandleInfo(style, 2 * r, out + r)
    if style == "d_shaped":
        r = rng.uniform(0.005, 0.011)
        length = min(max_length, rng.uniform(0.08, 0.22))
        out = rng.uniform(0.035, 0.055)
        bend = min(0.45 * out, 0.3 * length, rng.uniform(0.01, 0.025))
        half = 0.5 * length
        path = [p - half * u - 0.002 * n]
        for cu, cn, t0, t1 in ((-half + bend, out - bend, np.pi, np.pi / 2), (half - bend, out - bend, np.pi / 2, 0)):
            c = p + cu * u + cn * n
            path += list(mesh.arc_points(c, u, n, bend, t0, t1, 4))
        path.append(p + half * u - 0.002 * n)
        return mesh.tube(np.asarray(path), r), HandleInfo(style, 2 * r, out + r)
    if style == "knob":
        radius = rng.uniform(0.013, 0.022)
        neck_len = rng.uniform(0.015, 0.025)
        thick = rng.uniform(0.012, 0.02)
        neck = mesh.cylinder(p - 0.002 * n, p + neck_len * n, rng.uniform(0.005, 0.008), segments=12)
        head = mesh.lathe(p + neck_len * n, n, [(0.6 * radius, 0), (radius, 0.35 * thick), (radius, 0.7 * thick), (0.65 * radius, thick)])
        return [neck, head], HandleInfo(style, 2 * radius, neck_len + thick)
    if style == "edge_pull":
        length = min(max_length, rng.uniform(0.06, 0.2))
        out = rng.uniform(0.03, 0.045)
        plate = rng.uniform(0.008, 0.014)
        lip = rng.uniform(0.008, 0.015)
        fin = mesh.box(p + 0.5 * out * n, (out + 0.002, length, plate), bevel=0.002, axes=(n, u, v))
        hook = mesh.box(p + (out - 0.003) * n - 0.5 * lip * v, (0.006, length, lip + plate), bevel=0.0015, axes=(n, u, v))
        return [fin, hook], HandleInfo(style, plate + lip, out)
    if style == "ring":
        major = rng.uniform(0.018, 0.025)
        minor = rng.uniform(0.0035, 0.0055)
        boss = rng.uniform(0.008, 0.012)
        mount = mesh.cylinder(p - 0.002 * n, p + boss * n, rng.uniform(0.007, 0.01), segments=12)
        ring = mesh.torus(p + (boss + major) * n, v, major, minor, sectors=14)
        return [mount] + ring, HandleInfo(style, 2 * minor, boss + 2 * major + minor)
    if style == "lever":
        rose_r, rose_t = rng.uniform(0.022, 0.032), rng.uniform(0.008, 0.012)
        neck_len = rng.uniform(0.03, 0.04)
        arm_len = min(max_length, rng.uniform(0.09, 0.14))
        arm_w, arm_t = rng.uniform(0.015, 0.022), rng.uniform(0.012, 0.018)
        tip = p + (rose_t + neck_len) * n
        pieces = [
            mesh.cylinder(p - 0.002 * n, p + rose_t * n, rose_r, bevel=0.003),
            mesh.cylinder(p + rose_t * n, tip + 0.5 * arm_t * n, rng.uniform(0.008, 0.011), segments=14),
            mesh.box(tip + 0.5 * arm_len * u, (arm_t, arm_len + arm_w, arm_w), bevel=0.004, axes=(n, u, v)),
        ]
        return pieces, HandleInfo(style, arm_t, rose_t + neck_len + arm_t)
    if style == "cross":
        hub_r, hub_len = rng.uniform(0.012, 0.018), rng.uniform(0.03, 0.045)
        spoke_r = rng.uniform(0.005, 0.008)
        spoke_len = min(rng.uniform(0.04, 0.065), 0.5 * max_length)
        count = int(rng.choice([3, 4]))
        phase = rng.uniform(0, np.pi / count)
        end = p + hub_len * n
        pieces = [mesh.cylinder(p - 0.002 * n, end, hub_r, bevel=0.003)]
        for k in range(count):
            t = phase + 2 * np.pi * k / count
            d = np.cos(t) * u + np.sin(t) * v
            c = end - 0.6 * spoke_r * n
            pieces.append(mesh.cylinder(c, c + spoke_len * d, spoke_r, segments=12))
            pieces.append(mesh.lathe(c + spoke_len * d, d, [(spoke_r, 0), (1.6 * spoke_r, 0.3 * spoke_r), (1.6 * spoke_r, 1.6 * spoke_r), (0.8 * spoke_r, 2.4 * spoke_r)], segments=12))
        return pieces, HandleInfo(style, 2 * spoke_r * 1.6, hub_len + 1.6 * spoke_r)
    raise ValueError(f"unknown handle style {style!r}; valid styles: {', '.join(HANDLE_STYLES)}")
