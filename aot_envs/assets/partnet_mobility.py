"""The index reader: any folder in the PartNet-Mobility layout -> task instances.

One reader serves the real dataset and the procedural set (which is written in the same layout), so
every later stage has one code path. It imports neither sapien nor mani_skill.

Layout of one object (the folder name is its id)::

    <id>/mobility.urdf        links, visual/collision meshes, joints
    <id>/textured_objs/*.obj  meshes (often dozens per link)
    <id>/meta.json            {"model_cat": ...}
    <id>/semantics.txt        "<link> <joint kind> <semantic>" per line (optional)
    <id>/bounding_box.json    {"min": [...], "max": [...]} of the raw meshes (optional)

Where the data is found (`resolve_dataset_dir`): the `dataset_dir` argument, else the
`PARTNET_MOBILITY_DIR` environment variable, else ManiSkill's usual folder
`$MS_ASSET_DIR/partnet_mobility/dataset` (`MS_ASSET_DIR` defaults to `~/.maniskill/data`, as in
`mani_skill.ASSET_DIR`).

What becomes an instance. Every movable URDF joint of an object is one (object, joint) pair:
- `revolute` and `prismatic` joints keep their URDF limits (lower limits need not be zero);
- `continuous` joints are revolute with the finite range `CONTINUOUS_RANGE` = [0, pi/2]: a quarter
  turn is what opening a knob or a faucet handle means here;
- `fixed` joints (parts frozen by the annotators) are not movable and are skipped silently;
- joints with a missing or empty range, or of another kind (`floating`, `planar`), are skipped with a
  note.
Each pair gets exactly one task: the first of the 17 tasks of `aot_envs.tasks` that accepts its
(category, joint kind, link semantic), else `OpenAnyPart`. So the 17 task lists hold only real task
parts (a microwave's knobs and its button are not `OpenMicrowaveDoor`), and `OpenAnyPart` holds
everything else: every joint of categories outside the table (Laptop, Dishwasher, ...) and the
other moving parts of known categories.

Scale. Each object's bounding box is computed from the vertices of its links' visual meshes at
joint value 0 (forward kinematics of the URDF joint origins, with the meshes' `scale` attributes);
its largest side is mapped to the category's real-world size (`aot_envs.tasks.category_size`):
`scale = category_size / largest_extent`. Where `bounding_box.json` exists its largest side (times
the URDF mesh scale) is checked against ours, and a disagreement over 2% is noted. Objects already
at real size (the procedural set) are indexed with `normalize_scale=False` and get `scale = 1`.

Splits of the real dataset (`split_of`): `test` is every object, which is the paper's protocol
(AOTNet and the RL baselines train on procedural data only, so nothing leaks). For anyone who does
train on real objects, `train` and `val` are two disjoint halves chosen by a hash of the object id
(stable when objects are added or removed): train on `train`, report on `val`.

Messy data never crashes the index: an object that cannot be used is skipped and recorded as a
`Problem` (object, reason); the whole-folder errors (`DatasetError`: the folder does not exist, or
holds no PartNet-Mobility object) are raised, each naming the fix.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from aot_envs.assets.instance import Instance
from aot_envs.tasks import OPEN_ANY_PART, PRISMATIC, REVOLUTE, category_size, task_for

URDF_NAME = "mobility.urdf"
ENV_VAR = "PARTNET_MOBILITY_DIR"
CONTINUOUS_RANGE = (0.0, math.pi / 2)
"""Range given to `continuous` joints (radians): a quarter turn from the modelled pose."""
SPLITS = ("train", "val", "test")
BBOX_TOLERANCE = 0.02
"""Relative disagreement with `bounding_box.json` above which a note is recorded."""


class DatasetError(FileNotFoundError):
    """The dataset folder as a whole cannot be used (the message names the fix)."""


class ObjectError(ValueError):
    """One object cannot be used (the message names the fix); the index records it and goes on."""


@dataclass(frozen=True)
class Problem:
    """Something the index met in one object."""

    object_id: str
    reason: str
    skipped: bool = True
    """True when the object (or all of it that mattered) was left out; False for a note."""


@dataclass(frozen=True)
class UrdfMesh:
    """One `<visual>` or `<collision>` mesh of a link."""

    path: Path
    """Absolute path of the mesh file (it may not exist: `read_urdf` does not check)."""
    origin: np.ndarray
    """(4, 4) pose of the mesh in its link's frame."""
    scale: np.ndarray
    """(3,) the mesh element's `scale` attribute (ones where absent)."""


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    """URDF joint type as written: revolute, continuous, prismatic, fixed, floating, planar."""
    parent: str
    child: str
    origin: np.ndarray
    """(4, 4) pose of the joint frame (= the child link frame at q = 0) in the parent link frame."""
    lower: float | None
    upper: float | None
    friction: float | None = None
    """`<dynamics friction>`, None where the URDF gives none (PartNet-Mobility never does)."""
    damping: float | None = None
    """`<dynamics damping>`, as `friction`."""


@dataclass(frozen=True)
class UrdfModel:
    path: Path
    links: tuple[str, ...]
    visuals: dict[str, tuple[UrdfMesh, ...]]
    collisions: dict[str, tuple[UrdfMesh, ...]]
    joints: tuple[UrdfJoint, ...]
    inertial_links: frozenset[str] = frozenset()
    """Links whose `<inertial>` SAPIEN uses: nonzero mass and inertia (PartNet-Mobility gives none)."""
    invalid_inertial_links: frozenset[str] = frozenset()
    """Links whose `<inertial>` SAPIEN's parser rejects (a principal moment <= 0, e.g. rounded to 0)."""

    @property
    def root(self) -> str:
        children = {j.child for j in self.joints}
        roots = [name for name in self.links if name not in children]
        if len(roots) != 1:
            raise ObjectError(f"{self.path}: expected one root link, found {roots}; fix the URDF's joint tree")
        return roots[0]


@dataclass
class DatasetIndex:
    """What `index_dataset` found."""

    root: Path
    instances: list[Instance] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    n_objects: int = 0
    """Objects looked at (in the split), indexed or not."""


# --------------------------------------------------------------------------------------------- URDF


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll), the project's `R(a, b, c) = Z(c) Y(b) X(a)`."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array([float(v) for v in text.split()] if text else default, dtype=np.float64)


def _origin(element: ET.Element | None) -> np.ndarray:
    """(4, 4) pose of an `<origin xyz rpy>` element (identity where absent)."""
    pose = np.eye(4)
    if element is not None:
        pose[:3, :3] = _rpy_matrix(*_floats(element.get("rpy"), (0.0, 0.0, 0.0)))
        pose[:3, 3] = _floats(element.get("xyz"), (0.0, 0.0, 0.0))
    return pose


def _meshes(link: ET.Element, tag: str, base: Path) -> tuple[UrdfMesh, ...]:
    out = []
    for element in link.findall(tag):
        mesh = element.find("geometry/mesh")
        if mesh is None or not mesh.get("filename"):
            continue  # primitives (box, cylinder ...) carry no file to check or read
        filename = mesh.get("filename").removeprefix("package://")
        scale = _floats(mesh.get("scale"), (1.0, 1.0, 1.0))
        if scale.size == 1:
            scale = np.repeat(scale, 3)
        out.append(UrdfMesh((base / filename).resolve(), _origin(element.find("origin")), scale))
    return tuple(out)


def read_urdf(path: Path) -> UrdfModel:
    """Parse the links, meshes and joints of a URDF with the standard library."""
    path = Path(path)
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ObjectError(f"{path}: not valid XML ({e}); fix or re-download the object") from e
    links = robot.findall("link")
    joints = []
    for j in robot.findall("joint"):
        limit = j.find("limit")
        lower = upper = None
        if limit is not None and limit.get("lower") is not None and limit.get("upper") is not None:
            lower, upper = float(limit.get("lower")), float(limit.get("upper"))
        dynamics = j.find("dynamics")
        friction = damping = None
        if dynamics is not None:
            friction = float(dynamics.get("friction")) if dynamics.get("friction") is not None else None
            damping = float(dynamics.get("damping")) if dynamics.get("damping") is not None else None
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise ObjectError(f"{path}: joint {j.get('name')!r} lacks <parent> or <child>; fix the URDF")
        joints.append(
            UrdfJoint(
                name=j.get("name", ""),
                type=j.get("type", ""),
                parent=parent.get("link", ""),
                child=child.get("link", ""),
                origin=_origin(j.find("origin")),
                lower=lower,
                upper=upper,
                friction=friction,
                damping=damping,
            )
        )
    inertial, invalid = set(), set()
    for link in links:
        verdict = _inertial_verdict(link.find("inertial"))
        if verdict == "valid":
            inertial.add(link.get("name", ""))
        elif verdict == "invalid":
            invalid.add(link.get("name", ""))
    return UrdfModel(
        path=path,
        links=tuple(link.get("name", "") for link in links),
        visuals={link.get("name", ""): _meshes(link, "visual", path.parent) for link in links},
        collisions={link.get("name", ""): _meshes(link, "collision", path.parent) for link in links},
        joints=tuple(joints),
        inertial_links=frozenset(inertial),
        invalid_inertial_links=frozenset(invalid),
    )


def _inertial_verdict(element: ET.Element | None) -> str:
    """`absent` (SAPIEN computes mass from shapes), `valid`, or `invalid` (SAPIEN's parser asserts).

    Mirrors `sapien.wrapper.urdf_loader`: an inertial counts where mass != 0 and the inertia tensor
    is not all zeros; it must then be positive definite.
    """
    if element is None or element.find("mass") is None:
        return "absent"
    mass = float(element.find("mass").get("value", 0) or 0)
    i = element.find("inertia")
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    xx, xy, xz, yy, yz, zz = (float(i.get(n, 0) or 0) if i is not None else 0.0 for n in names)
    tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    if mass == 0 or not tensor.any():
        return "absent"
    return "valid" if mass > 0 and np.all(np.linalg.eigvalsh(tensor) > 0) else "invalid"


def link_poses_at_rest(model: UrdfModel) -> dict[str, np.ndarray]:
    """(4, 4) pose of every link in the root link's frame with all joints at 0."""
    poses = {model.root: np.eye(4)}
    by_parent: dict[str, list[UrdfJoint]] = {}
    for j in model.joints:
        by_parent.setdefault(j.parent, []).append(j)
    stack = [model.root]
    while stack:
        parent = stack.pop()
        for j in by_parent.get(parent, []):
            if j.child in poses:
                raise ObjectError(f"{model.path}: link {j.child!r} has two parents; fix the URDF's joint tree")
            poses[j.child] = poses[parent] @ j.origin
            stack.append(j.child)
    return poses


# ---------------------------------------------------------------------------------------------- OBJ


def read_mesh_vertices(path: Path) -> np.ndarray:
    """(N, 3) float64 vertex positions of a mesh file: OBJ read directly, other formats via trimesh."""
    if Path(path).suffix.lower() == ".obj":
        return read_obj_vertices(path)
    import trimesh

    return np.asarray(trimesh.load(path, force="mesh", process=False).vertices, dtype=np.float64).reshape(-1, 3)


def read_obj_vertices(path: Path) -> np.ndarray:
    """(N, 3) float64 vertex positions of an OBJ file (`v x y z [r g b]` lines; the rest ignored)."""
    rows = [line.split()[1:4] for line in Path(path).read_bytes().splitlines() if line.startswith(b"v ")]
    if not rows:
        return np.zeros((0, 3))
    return np.asarray(rows, dtype=np.float64)


def rest_bounds(model: UrdfModel) -> tuple[np.ndarray, np.ndarray]:
    """(3,), (3,): axis-aligned bounds of all visual meshes at joint value 0, in the root frame.

    Raises `ObjectError` where a mesh file is missing or no vertex is found.
    """
    poses = link_poses_at_rest(model)
    paths = dict.fromkeys(m.path for meshes in (*model.visuals.values(), *model.collisions.values()) for m in meshes)
    missing = [p for p in paths if not p.is_file()]
    if missing:
        shown = ", ".join(str(p.relative_to(model.path.parent)) if p.is_relative_to(model.path.parent) else str(p) for p in missing[:3])
        raise ObjectError(
            f"URDF references {len(missing)} missing mesh file(s) ({shown}{', ...' if len(missing) > 3 else ''}); "
            "re-download or re-extract the object so that textured_objs/ is complete"
        )
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for link, meshes in model.visuals.items():
        if link not in poses:
            continue  # a link outside the joint tree is not part of the articulation
        for mesh in meshes:
            v = read_mesh_vertices(mesh.path)
            if len(v) == 0:
                continue
            pose = poses[link] @ mesh.origin
            world = (v * mesh.scale) @ pose[:3, :3].T + pose[:3, 3]
            lo, hi = np.minimum(lo, world.min(0)), np.maximum(hi, world.max(0))
    if not np.all(np.isfinite(lo)):
        raise ObjectError("its visual meshes hold no vertex; re-download the object")
    return lo, hi


@lru_cache(maxsize=1024)
def read_urdf_cached(urdf: Path) -> tuple[UrdfModel, np.ndarray, np.ndarray]:
    """`read_urdf` and `rest_bounds` of a URDF file, cached for the loader (treat as read-only)."""
    model = read_urdf(urdf)
    return (model, *rest_bounds(model))


# ------------------------------------------------------------------------------------------- object


def read_category(obj_dir: Path) -> str:
    meta = obj_dir / "meta.json"
    if not meta.is_file():
        raise ObjectError("meta.json is missing; every PartNet-Mobility object needs one with its model_cat")
    try:
        category = json.loads(meta.read_text()).get("model_cat")
    except json.JSONDecodeError as e:
        raise ObjectError(f"meta.json is not valid JSON ({e}); fix or re-download it") from e
    if not category:
        raise ObjectError('meta.json has no "model_cat"; add the category, e.g. {"model_cat": "Door"}')
    return str(category)


def read_semantics(obj_dir: Path) -> dict[str, str] | None:
    """Link name -> semantic label from `semantics.txt`, or None where the file is missing."""
    path = obj_dir / "semantics.txt"
    if not path.is_file():
        return None
    labels = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 3:
            labels[parts[0]] = parts[2]
    return labels


def _bbox_json_extent(obj_dir: Path, model: UrdfModel) -> float | None:
    """Largest side of `bounding_box.json` in URDF units, or None where it cannot be compared."""
    path = obj_dir / "bounding_box.json"
    scales = {tuple(m.scale) for meshes in model.visuals.values() for m in meshes}
    if not path.is_file() or len(scales) != 1 or len(set(next(iter(scales)))) != 1:
        return None  # absent, or meshes scaled unevenly: the raw box says nothing about ours
    try:
        box = json.loads(path.read_text())
        extent = float(np.max(np.asarray(box["max"], float) - np.asarray(box["min"], float)))
    except (ValueError, KeyError, TypeError):
        return None
    return extent * next(iter(scales))[0]


def movable_joint_range(joint: UrdfJoint) -> tuple[str, float, float] | str:
    """(kind, lower, upper) of a movable joint, or the reason it is not one (`""` for `fixed`)."""
    if joint.type == "fixed":
        return ""
    if joint.type == "continuous":
        return (REVOLUTE, *CONTINUOUS_RANGE)
    if joint.type not in (REVOLUTE, PRISMATIC):
        return f"joint {joint.name!r} of type {joint.type!r} is not supported; skipped"
    if joint.lower is None or not (math.isfinite(joint.lower) and math.isfinite(joint.upper)) or joint.upper <= joint.lower:
        return f"joint {joint.name!r} has no usable <limit> (lower={joint.lower}, upper={joint.upper}); skipped"
    return (joint.type, joint.lower, joint.upper)


def index_object(obj_dir: Path, *, normalize_scale: bool = True) -> tuple[list[Instance], list[Problem]]:
    """The task instances of one object folder, plus notes.

    Raises `ObjectError` (naming the fix) where the object cannot be used at all: no URDF, a missing
    mesh, no meta.json category, or no movable joint.
    """
    obj_dir = Path(obj_dir).resolve()
    object_id = obj_dir.name
    urdf = obj_dir / URDF_NAME
    if not urdf.is_file():
        raise ObjectError(f"{URDF_NAME} is missing; this folder is not a PartNet-Mobility object")
    category = read_category(obj_dir)
    model = read_urdf(urdf)
    notes: list[Problem] = []
    movable = []
    for joint in model.joints:
        found = movable_joint_range(joint)
        if isinstance(found, str):
            if found:
                notes.append(Problem(object_id, found, skipped=False))
        else:
            movable.append((joint, *found))
    if not movable:
        why = "; ".join(n.reason for n in notes) or "only fixed ones"
        raise ObjectError(
            f"the URDF has no movable joint ({why}); nothing to open. Use an object with a "
            "revolute, continuous or prismatic joint, or unfreeze a part in its URDF"
        )
    lo, hi = rest_bounds(model)
    extent = float(np.max(hi - lo))
    if extent <= 1e-9:
        raise ObjectError("its meshes have zero size; re-download the object")
    reference = _bbox_json_extent(obj_dir, model)
    if reference is not None and abs(extent / reference - 1.0) > BBOX_TOLERANCE:
        notes.append(
            Problem(object_id, f"largest side {extent:.4g} disagrees with bounding_box.json ({reference:.4g}); using ours", skipped=False)
        )
    scale = category_size(category) / extent if normalize_scale else 1.0
    if model.invalid_inertial_links:
        notes.append(Problem(object_id, f"links {sorted(model.invalid_inertial_links)} have an invalid <inertial> "
                             "(a principal moment <= 0); the loader recomputes their mass", skipped=False))
    semantics = read_semantics(obj_dir)
    if semantics is None:
        notes.append(Problem(object_id, "no semantics.txt: tasks assigned from joint kinds alone", skipped=False))
    instances = []
    for joint, kind, lower, upper in movable:
        semantic = None if semantics is None else semantics.get(joint.child)
        task = task_for(category, kind, semantic) or OPEN_ANY_PART
        instances.append(
            Instance(
                object_id=object_id,
                urdf=urdf,
                category=category,
                task=task.name,
                joint=joint.name,
                link=joint.child,
                joint_kind=kind,
                semantic=semantic,
                lower=float(lower),
                upper=float(upper),
                scale=float(scale),
            )
        )
    return instances, notes


# ------------------------------------------------------------------------------------------ dataset


def default_dataset_dir() -> Path:
    """`$PARTNET_MOBILITY_DIR`, else ManiSkill's `$MS_ASSET_DIR/partnet_mobility/dataset`."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR]).expanduser()
    asset_dir = Path(os.environ.get("MS_ASSET_DIR", Path.home() / ".maniskill" / "data")).expanduser()
    return asset_dir / "partnet_mobility" / "dataset"


def resolve_dataset_dir(dataset_dir: str | Path | None = None) -> Path:
    """The dataset folder to read: `dataset_dir`, else `default_dataset_dir()`; it must exist."""
    root = Path(dataset_dir).expanduser() if dataset_dir is not None else default_dataset_dir()
    if not root.is_dir():
        how = "the dataset_dir argument" if dataset_dir is not None else f"${ENV_VAR} or ManiSkill's default folder"
        raise DatasetError(
            f"PartNet-Mobility folder {root} (from {how}) does not exist. Download the dataset "
            f"(https://sapien.ucsd.edu/downloads) and pass its folder as dataset_dir / --dataset-dir, or set "
            f"{ENV_VAR}; or use the procedural set (source='procedural')."
        )
    return root.resolve()


def object_dirs(root: Path) -> list[Path]:
    """Object folders under `root` (folders holding a URDF), sorted; `root` itself if it is one."""
    if (root / URDF_NAME).is_file():
        return [root]
    return sorted((p for p in root.iterdir() if p.is_dir() and (p / URDF_NAME).is_file()), key=lambda p: p.name)


def split_of(object_id: str) -> str:
    """`train` or `val`: a stable hash half of the real dataset (`test` is every object)."""
    return "train" if hashlib.sha256(object_id.encode()).digest()[0] % 2 == 0 else "val"


def in_split(object_id: str, split: str) -> bool:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid splits: {', '.join(SPLITS)}")
    return split == "test" or split_of(object_id) == split


def index_dataset(
    dataset_dir: str | Path | None = None, *, split: str = "test", normalize_scale: bool = True
) -> DatasetIndex:
    """Index every object of a split of a PartNet-Mobility-layout folder.

    `split` selects objects with `in_split` (`test` = all). Objects that cannot be used are recorded
    in `problems`, never raised; a folder that does not exist or holds no object raises `DatasetError`.
    """
    root = resolve_dataset_dir(dataset_dir)
    dirs = object_dirs(root)
    if not dirs:
        raise DatasetError(
            f"{root} holds no PartNet-Mobility object (no <id>/{URDF_NAME} inside). Point dataset_dir / "
            f"{ENV_VAR} at the folder that contains the object folders (e.g. .../partnet_mobility/dataset)."
        )
    index = DatasetIndex(root=root)
    for obj_dir in dirs:
        if not in_split(obj_dir.name, split):
            continue
        index.n_objects += 1
        try:
            instances, notes = index_object(obj_dir, normalize_scale=normalize_scale)
        except ObjectError as e:
            index.problems.append(Problem(obj_dir.name, str(e)))
            continue
        except Exception as e:  # noqa: BLE001 - one unreadable object must not stop the index
            index.problems.append(Problem(obj_dir.name, f"could not be read ({type(e).__name__}: {e}); fix or re-download it"))
            continue
        index.instances.extend(instances)
        index.problems.extend(notes)
    return index
