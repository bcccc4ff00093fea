"""The in-memory articulated object that a category generator builds and `urdf.write_object` saves.

Geometry is given in the object frame at the closed state (every joint at its lower limit, 0):
z-up, resting on z = 0, centred on the z axis, front (the side with the handles) facing -x.
Every link frame has the object's orientation; a movable link's frame sits on its joint axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mesh import Piece

# Densities in kg/m^3 of the solids the pieces stand for. Hollow objects modelled as solid hulls
# (a fridge door, a kettle body) get an effective density of shell mass over hull volume.
DENSITY = {
    "wood": 600.0,        # boards, doors, drawers
    "plastic": 950.0,     # switches, trash cans, buckets (thin walls)
    "metal": 2700.0,      # handles, knobs, wire (aluminium / hollow steel)
    "glass": 2500.0,
    "steel": 7800.0,      # thin sheet steel (pot walls)
    "safe": 1200.0,       # safe doors and walls: steel skins around a fire-proofing filler
    "shell": 250.0,       # foam-filled or hollow panels: appliance doors, kettle bodies, domed lids
    # A double-hung window sash hangs on spring balances that carry most (~80%) of its weight;
    # a URDF has no springs, so the sliding sash's glass gets an effective density instead.
    "balanced_glass": 500.0,
}

# PartNet-Mobility's words for how a link moves (column 2 of semantics.txt).
HINGE, SLIDER, STATIC, FREE, HEAVY = "hinge", "slider", "static", "free", "heavy"


@dataclass
class Part:
    """A named group of convex pieces of one link: one OBJ file, one `o` block per piece."""

    name: str
    """Group name, e.g. `door`, `handle`, `frame`; handles are always named `handle`."""
    pieces: list[Piece]
    material: str
    """Key of `DENSITY` (also the OBJ material)."""
    color: tuple[float, float, float]


@dataclass
class Link:
    semantic: str
    """Label in semantics.txt, e.g. `rotation_door`, `drawer`, `furniture_body`."""
    motion: str
    """PartNet word: `hinge`, `slider`, `static`, `free` or `heavy`."""
    parts: list[Part] = field(default_factory=list)
    name: str = ""
    """`link_<i>`; assigned by `ObjectModel.add_link`."""


@dataclass
class Joint:
    child: Link
    parent: Link
    kind: str
    """`revolute`, `prismatic` or `fixed`."""
    origin: np.ndarray
    """A point `(3,)` on the axis, object frame, closed state: the child link's frame origin."""
    axis: np.ndarray
    """Unit direction `(3,)`; the part opens towards positive joint values."""
    lower: float = 0.0
    upper: float = 0.0


@dataclass
class HandleInfo:
    """What a gripper meets on a handle (checked by the tests, saved in meta.json)."""

    style: str
    grip_thickness: float
    """Extent the fingers close across, metres (Panda opening is 0.08)."""
    protrusion: float
    """How far the handle stands out of its surface, metres."""


@dataclass
class ObjectModel:
    category: str
    seed: int
    body: Link
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)
    handles: list[tuple[Link, HandleInfo]] = field(default_factory=list)
    styles: dict[str, str] = field(default_factory=dict)
    """Named style choices (layout, lid kind, ...), saved in meta.json for people and tests."""

    @classmethod
    def create(cls, category: str, seed: int, body_semantic: str, body_motion: str) -> "ObjectModel":
        model = cls(category=category, seed=seed, body=Link(body_semantic, body_motion))
        return model

    def add_link(self, semantic: str, motion: str) -> Link:
        """A new movable link; names are `link_0, link_1, ...`, the body takes the last index."""
        link = Link(semantic, motion, name=f"link_{len(self.links)}")
        self.links.append(link)
        return link

    def add(self, link: Link, name: str, pieces: list[Piece], material: str, color) -> None:
        if not pieces:
            return
        link.parts.append(Part(name, list(pieces), material, tuple(float(c) for c in color)))

    def add_handle(self, link: Link, pieces: list[Piece], info: HandleInfo, material: str, color) -> None:
        self.add(link, "handle", pieces, material, color)
        self.handles.append((link, info))

    def add_joint(self, child: Link, parent: Link, kind: str, origin, axis, lower: float, upper: float) -> Joint:
        axis = np.asarray(axis, dtype=np.float64)
        joint = Joint(child, parent, kind, np.asarray(origin, dtype=np.float64),
                      axis / np.linalg.norm(axis), float(lower), float(upper))
        self.joints.append(joint)
        return joint

    def all_links(self) -> list[Link]:
        """Movable links in creation order, then the body (named last, as in PartNet)."""
        self.body.name = f"link_{len(self.links)}"
        return self.links + [self.body]
