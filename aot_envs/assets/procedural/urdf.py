"""Write an `ObjectModel` to disk in the PartNet-Mobility layout.

```
<id>/mobility.urdf            links link_0.. (body last) + base, joints joint_0..
<id>/textured_objs/<link>-<part>.obj    one `o` block per convex piece, flat normals
<id>/textured_objs/materials.mtl        plain colours, no textures
<id>/meta.json                {"model_cat": ..., ...}
<id>/semantics.txt            "<link> <hinge|slider|static|free|heavy> <semantic>"
```

Visual and collision elements reference the same OBJ files, as in the real data, so a loader that
splits collisions by `o` block gets one convex hull per piece, and one that does not still gets
separate hulls for a door and its handle (they are different files).

Physics: every link has an `<inertial>` computed from its pieces at their material's density, and
every joint a `<dynamics>` whose damping gives the part a time constant of `DAMPING_TIME_S` (the
opening slows to rest within about that time once the pull stops) and a small PhysX friction
coefficient. Note: SAPIEN 3.0.3's URDF loader applies the damping (as drive damping) but ignores
the friction, leaving PhysX's default 0.05, which jams heavy doors; loaders must call
`joint.set_friction(...)` with the file's value (`aot_envs.assets.loading` does).
Output is byte-deterministic: fixed float formatting, no timestamps, sorted keys.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .mesh import cross_rows, mass_properties, triangulate
from .model import DENSITY, ObjectModel

DAMPING_TIME_S = 0.25
"""Inertia / damping of a movable joint: how fast a part settles once released."""
JOINT_FRICTION = 0.005
"""PhysX joint friction coefficient (scales with the joint's constraint force)."""
MIN_DAMPING = 0.02
"""Floor of the damping so tiny parts (switch toggles) do not rattle."""
EFFORT, VELOCITY = 100.0, 2.0  # URDF <limit> effort (N or Nm) and velocity (m/s or rad/s)


def fmt(x: float) -> str:
    """Fixed 6-decimal float without a negative zero."""
    return f"{round(float(x), 6) + 0.0:.6f}"


def fsci(x: float, scale: float) -> str:
    """Float in 7 significant digits; values below 1e-9 of `scale` (round-off) are written as 0."""
    x = float(x)
    return f"{(0.0 if abs(x) < 1e-9 * scale else x) + 0.0:.6e}"


def fvec(v) -> str:
    return " ".join(fmt(x) for x in v)


def _rows(prefix: str, values: np.ndarray) -> str:
    """Lines `prefix x y z` for each row of `values (N, 3)`, fixed 6 decimals, no negative zeros."""
    values = np.round(np.asarray(values, dtype=np.float64), 6) + 0.0
    return (f"{prefix} %.6f %.6f %.6f\n" * len(values)) % tuple(values.ravel())


def _obj_text(part_name: str, pieces, material: str, offset: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    """OBJ text of one part (one `o` block per piece) and its whole mesh (verts, faces), link frame.

    All pieces are formatted in one go and then cut into blocks: per-piece formatting would
    dominate the time to generate a split.
    """
    meshes = [triangulate(np.asarray(piece) - offset) for piece in pieces]
    nv = np.cumsum([0] + [len(v) for v, _ in meshes])
    nf = np.cumsum([0] + [len(f) for _, f in meshes])
    verts = np.concatenate([v for v, _ in meshes])
    faces = np.concatenate([f + nv[i] for i, (_, f) in enumerate(meshes)])
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    normals = cross_rows(b - a, c - a)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 1e-12, normals / np.maximum(length, 1e-12), 0.0)
    idx = np.empty((len(faces), 6), dtype=np.int64)
    idx[:, 0::2] = faces + 1
    idx[:, 1::2] = np.arange(1, len(faces) + 1)[:, None]
    v_lines = _rows("v", verts).splitlines(keepends=True)
    n_lines = _rows("vn", normals).splitlines(keepends=True)
    f_lines = (("f %d//%d %d//%d %d//%d\n" * len(faces)) % tuple(idx.ravel())).splitlines(keepends=True)
    chunks = ["mtllib materials.mtl\n"]
    for k in range(len(meshes)):
        chunks.append(f"o {part_name}_{k}\nusemtl {material}\n")
        chunks += v_lines[nv[k]:nv[k + 1]] + n_lines[nf[k]:nf[k + 1]] + f_lines[nf[k]:nf[k + 1]]
    return "".join(chunks), verts, faces


def _inertial(meshes_with_density) -> tuple[float, np.ndarray, np.ndarray]:
    """Total mass, centre of mass `(3,)` and inertia `(3, 3)` about it, in the link frame."""
    props = [mass_properties(v, f, d) for v, f, d in meshes_with_density]
    mass = sum(m for m, _, _ in props)
    com = sum(m * c for m, c, _ in props) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in props:
        r = c - com
        inertia += i + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


def _damping(kind: str, axis: np.ndarray, mass: float, com: np.ndarray, inertia: np.ndarray) -> float:
    """Damping that gives the link the time constant `DAMPING_TIME_S` about/along its joint.

    `com` is relative to the joint origin (the link frame origin lies on the axis).
    """
    if kind == "prismatic":
        effective = mass
    else:
        r = com
        about_origin = inertia + mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
        effective = float(axis @ about_origin @ axis)
    return max(effective / DAMPING_TIME_S, MIN_DAMPING)


def write_object(model: ObjectModel, out_dir: Path, object_id: str, meta_extra: dict | None = None) -> Path:
    """Write `model` as `<out_dir>/<object_id>/` and return that folder."""
    root = Path(out_dir) / object_id
    objs = root / "textured_objs"
    objs.mkdir(parents=True, exist_ok=True)
    links = model.all_links()
    origin_of = {id(model.body): np.zeros(3)}
    for joint in model.joints:
        origin_of[id(joint.child)] = joint.origin

    materials: dict[str, tuple] = {}
    link_xml, inertials = [], {}
    for link in links:
        offset = origin_of[id(link)]
        visuals, collisions, dense = [], [], []
        seen: dict[str, int] = {}
        for part in link.parts:
            mat_name = f"{part.material}_{'_'.join(f'{int(round(c * 255)):02x}' for c in part.color)}"
            materials[mat_name] = part.color
            text, verts, faces = _obj_text(part.name, part.pieces, mat_name, offset)
            seen[part.name] = seen.get(part.name, 0) + 1  # two `frame` parts get two files
            suffix = "" if seen[part.name] == 1 else f"_{seen[part.name]}"
            filename = f"{link.name}-{part.name}{suffix}.obj"
            (objs / filename).write_text(text)
            dense.append((verts, faces, DENSITY[part.material]))
            mesh = f'\t\t\t<geometry>\n\t\t\t\t<mesh filename="textured_objs/{filename}"/>\n\t\t\t</geometry>\n'
            origin = '\t\t\t<origin xyz="0 0 0"/>\n'
            visuals.append(f'\t\t<visual name="{part.name}-{len(visuals)}">\n{origin}{mesh}\t\t</visual>\n')
            collisions.append(f"\t\t<collision>\n{origin}{mesh}\t\t</collision>\n")
        mass, com, inertia = _inertial(dense)
        inertials[id(link)] = (mass, com, inertia)
        i = inertia
        e = lambda x: fsci(x, np.trace(inertia))  # tiny parts (switch toggles) need more than 6 decimals
        inertial = (
            "\t\t<inertial>\n"
            f'\t\t\t<origin xyz="{fvec(com)}"/>\n'
            f'\t\t\t<mass value="{fsci(mass, mass)}"/>\n'
            f'\t\t\t<inertia ixx="{e(i[0, 0])}" ixy="{e(i[0, 1])}" ixz="{e(i[0, 2])}" '
            f'iyy="{e(i[1, 1])}" iyz="{e(i[1, 2])}" izz="{e(i[2, 2])}"/>\n'
            "\t\t</inertial>\n"
        )
        link_xml.append(f'\t<link name="{link.name}">\n{inertial}{"".join(visuals)}{"".join(collisions)}\t</link>\n')

    joint_xml = []
    for n, joint in enumerate(model.joints):
        rel = joint.origin - origin_of[id(joint.parent)]
        mass, com, inertia = inertials[id(joint.child)]
        damping = _damping(joint.kind, joint.axis, mass, com, inertia)
        joint_xml.append(
            f'\t<joint name="joint_{n}" type="{joint.kind}">\n'
            f'\t\t<origin xyz="{fvec(rel)}"/>\n'
            f'\t\t<axis xyz="{fvec(joint.axis)}"/>\n'
            f'\t\t<child link="{joint.child.name}"/>\n'
            f'\t\t<parent link="{joint.parent.name}"/>\n'
            f'\t\t<limit lower="{fmt(joint.lower)}" upper="{fmt(joint.upper)}" effort="{fmt(EFFORT)}" velocity="{fmt(VELOCITY)}"/>\n'
            f'\t\t<dynamics damping="{fmt(damping)}" friction="{fmt(JOINT_FRICTION)}"/>\n'
            "\t</joint>\n"
        )
    joint_xml.append(
        f'\t<joint name="joint_{len(model.joints)}" type="fixed">\n'
        '\t\t<origin xyz="0 0 0"/>\n'
        f'\t\t<child link="{model.body.name}"/>\n'
        '\t\t<parent link="base"/>\n'
        "\t</joint>\n"
    )
    urdf = ('<?xml version="1.0" ?>\n'
            f'<robot name="{object_id}">\n\t<link name="base"/>\n'
            + "".join(link_xml) + "".join(joint_xml) + "</robot>\n")
    (root / "mobility.urdf").write_text(urdf)

    mtl = "".join(f"newmtl {name}\nKd {fvec(c)}\nKa 0.000000 0.000000 0.000000\nKs 0.100000 0.100000 0.100000\nNs 20.000000\nd 1.000000\n\n"
                  for name, c in sorted(materials.items()))
    (objs / "materials.mtl").write_text(mtl)
    (root / "semantics.txt").write_text("".join(f"{l.name} {l.motion} {l.semantic}\n" for l in links))

    meta = {
        "model_cat": model.category,
        "model_id": object_id,
        "anno_id": object_id,
        "source": "procedural",
        "seed": model.seed,
        "front": "-x",
        "styles": model.styles,
        "handles": [{"link": link.name, "style": h.style, "grip_thickness_m": round(h.grip_thickness, 6),
                     "protrusion_m": round(h.protrusion, 6)} for link, h in model.handles],
    }
    meta.update(meta_extra or {})
    (root / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return root
