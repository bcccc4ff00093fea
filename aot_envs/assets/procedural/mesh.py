"""Convex pieces: the geometric atoms of every procedural object.

A *piece* is a stack of rings, an array `(K, M, 3)`: K convex polygons of M points each, ordered
the same way round, lofted into a closed surface (side quads between consecutive rings, fans on
the first and last ring). Every builder here returns pieces that are convex (or, for a lathe,
as convex as its profile), so each one is written as one `o` block of an OBJ and used as one
convex collision shape (SAPIEN's `load_multiple_collisions_from_file` splits an OBJ by `o`).
Non-convex shapes (tubes, rings, bucket walls) are returned as lists of pieces.

Bevels and rounded edges are built in: a chamfered box is a stack of four rings (inner
rectangle, octagon, octagon, inner rectangle), a rounded cylinder a stack of four circles, so no
object is an exact union of boxes and cylinders. Lofting needs no hull computation, which keeps
generating a whole split within seconds.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

Piece = np.ndarray
"""A ring stack `(K, M, 3)` in metres (see the module docstring)."""

EX, EY, EZ = np.eye(3)


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of `(N, 3)` arrays (np.cross is several times slower on small arrays)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError("zero-length direction vector")
    return v / n


def orthonormal_frame(axis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two unit vectors `(u, v)` perpendicular to `axis` and the unit axis `w`, right-handed."""
    w = _unit(axis)
    helper = EX if abs(w[0]) < 0.9 else EY
    u = _unit(np.cross(helper, w))
    v = np.cross(w, u)
    return u, v, w


def rotation_matrix(axis, angle: float) -> np.ndarray:
    """Rodrigues rotation `(3, 3)` by `angle` radians about the unit direction `axis`."""
    k = _unit(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def rotate_pieces(pieces: list[Piece], pivot, axis, angle: float) -> list[Piece]:
    """Pieces rotated by `angle` about the line through `pivot` along `axis`."""
    rot = rotation_matrix(axis, angle)
    pivot = np.asarray(pivot, dtype=np.float64)
    return [(p - pivot) @ rot.T + pivot for p in pieces]


def loft(rings) -> Piece:
    """Stack rings `[(M, 3), ...]` (same M, same winding) into one piece `(K, M, 3)`."""
    return np.stack([np.asarray(r, dtype=np.float64) for r in rings])


def rect_ring(center, size_u: float, size_v: float, u=EX, v=EY) -> np.ndarray:
    """The 4 corners `(4, 3)` of a rectangle of sides `size_u` along `u` and `size_v` along `v`."""
    c, u, v = np.asarray(center, float), np.asarray(u, float) * size_u / 2, np.asarray(v, float) * size_v / 2
    return np.stack([c - u - v, c + u - v, c + u + v, c - u + v])


def box(center, size, bevel: float = 0.0, axes=None) -> Piece:
    """Box of full extents `size = (a, b, c)` along `axes` (default x, y, z), edges chamfered by `bevel`."""
    hx, hy, hz = np.asarray(size, dtype=np.float64) / 2
    b = float(min(bevel, 0.45 * min(hx, hy, hz)))
    if b <= 0:
        local = np.stack([[(-hx, -hy, z), (hx, -hy, z), (hx, hy, z), (-hx, hy, z)] for z in (-hz, hz)])
    else:
        ix, iy = hx - b, hy - b
        inner = [(ix, -iy), (ix, -iy), (ix, iy), (ix, iy), (-ix, iy), (-ix, iy), (-ix, -iy), (-ix, -iy)]
        octagon = [(ix, -hy), (hx, -iy), (hx, iy), (ix, hy), (-ix, hy), (-hx, iy), (-hx, -iy), (-ix, -hy)]
        local = np.stack([[(x, y, z) for x, y in ring] for ring, z in
                          ((inner, -hz), (octagon, -hz + b), (octagon, hz - b), (inner, hz))])
    frame = np.eye(3) if axes is None else np.asarray(axes, dtype=np.float64)
    return local @ frame + np.asarray(center, dtype=np.float64)


def _ring(center, u, v, radius: float, segments: int, phase: float = 0.0) -> np.ndarray:
    t = phase + np.linspace(0, 2 * np.pi, segments, endpoint=False)
    return center + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


def cylinder(p0, p1, radius: float, bevel: float = 0.0, segments: int = 16) -> Piece:
    """Cylinder from point `p0` to `p1`; a `bevel` rounds both rims (a stack of four rings)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    u, v, w = orthonormal_frame(p1 - p0)
    length = float(np.linalg.norm(p1 - p0))
    bevel = float(min(bevel, 0.45 * radius, 0.45 * length))
    if bevel <= 0:
        return loft([_ring(p0, u, v, radius, segments), _ring(p1, u, v, radius, segments)])
    return loft([
        _ring(p0, u, v, radius - bevel, segments), _ring(p0 + bevel * w, u, v, radius, segments),
        _ring(p1 - bevel * w, u, v, radius, segments), _ring(p1, u, v, radius - bevel, segments),
    ])


def lathe(center, axis, profile, segments: int = 24) -> Piece:
    """Solid of revolution about `axis` through `center`; `profile` is a list of (radius, height).

    A concave profile gives a slightly non-convex piece; its collision shape is its hull.
    """
    u, v, w = orthonormal_frame(axis)
    center = np.asarray(center, float)
    return loft([_ring(center + h * w, u, v, max(r, 1e-4), segments) for r, h in profile])


def tube(path, radius: float, segments: int = 12) -> list[Piece]:
    """A round bar swept along a polyline `path (K, 3)`: one convex cylinder per segment."""
    path = np.asarray(path, float)
    return [cylinder(path[i], path[i + 1], radius, segments=segments) for i in range(len(path) - 1)]


def arc_points(center, u, v, radius: float, start: float, stop: float, count: int) -> np.ndarray:
    """`count` points `(count, 3)` on the circle `center + r (cos t u + sin t v)` for t in [start, stop]."""
    t = np.linspace(start, stop, count)
    return np.asarray(center, float) + radius * (np.cos(t)[:, None] * np.asarray(u) + np.sin(t)[:, None] * np.asarray(v))


def torus(center, axis, major: float, minor: float, sectors: int = 16) -> list[Piece]:
    """A ring of tube radius `minor` around `axis`: one convex piece per sector."""
    u, v, _ = orthonormal_frame(axis)
    pts = arc_points(center, u, v, major, 0, 2 * np.pi, sectors + 1)
    return tube(pts, minor)


def shell_of_revolution(center, profile_out, profile_in, sectors: int = 16) -> list[Piece]:
    """A thin-walled vertical shell (bucket or pot wall) split into `sectors` convex wedges.

    `profile_out` / `profile_in`: (radius, height) pairs of the outer and inner wall, bottom to
    top, paired one to one. Each wedge is lofted through quadrilaterals at those heights.
    """
    if len(profile_out) != len(profile_in):
        raise ValueError("profile_out and profile_in need the same number of (radius, height) pairs")
    center = np.asarray(center, float)
    t = np.linspace(0, 2 * np.pi, sectors + 1)
    pieces = []
    for a0, a1 in zip(t[:-1], t[1:]):
        d0, d1 = np.array([np.cos(a0), np.sin(a0), 0.0]), np.array([np.cos(a1), np.sin(a1), 0.0])
        rings = [[center + ro * d0 + ho * EZ, center + ro * d1 + ho * EZ, center + ri * d1 + hi * EZ, center + ri * d0 + hi * EZ]
                 for (ro, ho), (ri, hi) in zip(profile_out, profile_in)]
        pieces.append(loft(rings))
    return pieces


# --- hulls, mass properties ---------------------------------------------------------------------

@lru_cache(maxsize=None)
def _loft_faces(rings: int, points: int) -> np.ndarray:
    """Triangles `(F, 3)` of a closed loft over `rings` rings of `points` vertices each."""
    k, i = np.meshgrid(np.arange(rings - 1), np.arange(points), indexing="ij")
    a = k * points + i
    b = k * points + (i + 1) % points
    c, d = b + points, a + points
    sides = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    fan = np.arange(1, points - 1)
    first = np.stack([np.zeros_like(fan), fan + 1, fan], -1)
    last = (rings - 1) * points + np.stack([np.zeros_like(fan), fan, fan + 1], -1)
    faces = np.concatenate([sides, first, last])
    faces.setflags(write=False)
    return faces


def triangulate(piece: Piece) -> tuple[np.ndarray, np.ndarray]:
    """Vertices `(K*M, 3)` and outward-wound triangles `(F, 3)` of a piece."""
    piece = np.asarray(piece, dtype=np.float64)
    if piece.ndim != 3 or piece.shape[0] < 2 or piece.shape[1] < 3 or piece.shape[2] != 3:
        raise ValueError(f"a piece is a ring stack (K>=2, M>=3, 3), got shape {piece.shape}")
    verts = piece.reshape(-1, 3)
    faces = _loft_faces(*piece.shape[:2])
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.einsum("ij,ij->i", a, cross_rows(b, c)).sum() < 0:  # rings wound the other way round
        faces = faces[:, ::-1]
    return verts, np.ascontiguousarray(faces)


def mass_properties(verts: np.ndarray, faces: np.ndarray, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass `(3,)` and inertia tensor about the centre of mass `(3, 3)` of a closed mesh.

    Exact for a uniform solid: sums signed tetrahedra from the origin to each outward triangle.
    """
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    det = np.einsum("ij,ij->i", a, cross_rows(b, c))  # 6 x signed tetra volumes
    volume = det.sum() / 6.0
    if volume <= 0:
        raise ValueError("degenerate piece with zero volume")
    com = (det[:, None] * (a + b + c)).sum(axis=0) / (24.0 * volume)
    # Second moment: sum over tetras of det/120 * (sum_i v_i v_i^T + (sum v)(sum v)^T).
    s = a + b + c
    second = (np.einsum("i,ij,ik->jk", det, s, s)
              + np.einsum("i,ij,ik->jk", det, a, a) + np.einsum("i,ij,ik->jk", det, b, b)
              + np.einsum("i,ij,ik->jk", det, c, c)) / 120.0
    mass = density * volume
    second = density * second - mass * np.outer(com, com)
    inertia = np.trace(second) * np.eye(3) - second
    return float(mass), com, inertia
