"""Physics-ready loading of one task instance into a ManiSkill scene.

`load_articulation(scene, instance)` loads the object's URDF with SAPIEN's URDF loader (as
ManiSkill's PartNet-Mobility builder does: `scene.create_urdf_loader()`, `loader.scale`,
`load_multiple_collisions_from_file`, which makes one convex hull per `o`/`g` block of each OBJ) and
then makes the object something a gripper can actually move:

- **Masses.** PartNet-Mobility URDFs give no inertia, so SAPIEN fills every collision hull as a solid
  at water density (a drawer of 19179 came out at 336 kg, and joint friction grows with that load).
  Real furniture parts are panels. Each link's mass is set to that of a shell
  (`PhysicsConfig.areal_density_kg_m2` times half the area of its collision hulls: a thin panel's
  hull has two faces) or of a solid at `solid_density_kg_m3`, whichever is lighter, clipped to
  [`min_link_mass_kg`, `max_link_mass_kg`] (`max_base_mass_kg` for the body: the links welded to
  the root by fixed joints, whose mass matters only with `fix_root=False`). The inertia tensor is
  SAPIEN's solid-hull tensor scaled by the same factor, so the centre of mass and principal axes
  stay those of the geometry.
- **Joints.** As in ManiSkill's TurnFaucet task (`set_friction`, `set_drive_properties(0, damping)`),
  the target joint gets a small friction and a passive damping (no stiffness), so that it stays
  where it is left, does not swing open from a light touch, and moves under a gripper's ~30 N pull.
  PhysX joint friction scales with the joint's load, and damping only slows a fall, so a part whose
  0% is not at rest under gravity would drift open (7 of the 514 procedural test instances, all
  windows, opened 4-10% in 3 s untouched; the dev bucket 100448's upright handle fell to 47%). The
  env adds a static hold to such joints (`aot_envs.assets.joint_hold`).
  The other movable joints are frozen as `fixed` at their modelled pose (value 0) by default, so
  only the target part moves; with `freeze_other_joints=False` they stay movable, with more
  friction and damping (also as TurnFaucet does for its non-target joints).
- **Continuous joints** become limited revolute joints over the instance's range (see
  `partnet_mobility.CONTINUOUS_RANGE`).
- **Collisions.** All links of the object share bit `OBJECT_COLLISION_BIT` of collision group 2, so
  the object does not collide with itself (PartNet's overlapping hulls would otherwise jam its
  joints) nor with any other object loaded here; call `exclude_from_object_collisions(ground)` on
  the ground so that a fixed object does not touch it either (not with `fix_root=False`).
- **URDF-given physics wins.** Links with a valid `<inertial>` (the procedural set writes them) keep
  it, and joints with `<dynamics>` keep their friction and damping; the rules above fill the gaps.
- **Missing textures, broken inertia.** A `.mtl` that names a missing texture makes SAPIEN's renderer
  fail with a filesystem error, and an `<inertial>` with a principal moment <= 0 makes its URDF
  parser assert. Such an object is loaded, with a warning, from a repaired copy in a writable cache
  (`AOT_CACHE_DIR`, default `~/.cache/aot_suite/`; OBJ files copied, `.mtl` files rewritten without
  texture maps, the bad `<inertial>` elements dropped so that the mass rule above applies).
- **Placement.** By default the object stands with the bottom of its rest-pose bounding box on z = 0,
  centred on the z axis.

Joint values are in SAPIEN units: radians, or metres after `instance.scale` (so a prismatic range
is the URDF's range times the scale). "Open fraction" 0 is the lower limit, 1 the upper limit.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sapien
import torch

from aot_envs.assets.instance import Instance
from aot_envs.assets.partnet_mobility import PRISMATIC, read_urdf_cached

OBJECT_COLLISION_BIT = 29
"""Bit of collision group 2 shared by every loaded object's links (and whatever should ignore them)."""
TEXTURE_MAP = re.compile(r"^\s*(map_\w+|bump|disp|decal|refl)\s+(.+?)\s*$", re.IGNORECASE)


@dataclass(frozen=True)
class PhysicsConfig:
    """Physical properties given to loaded objects (see the module docstring)."""

    solid_density_kg_m3: float = 600.0
    """Density of solid parts (wood, plastic)."""
    areal_density_kg_m2: float = 9.0
    """Mass per square metre of panel: 1.5 cm of 600 kg/m^3 board."""
    min_link_mass_kg: float = 0.05
    max_link_mass_kg: float = 8.0
    """No movable part (a door, a drawer, a lid) is heavier than this."""
    max_base_mass_kg: float = 60.0
    """Cap on the object's body (links welded to the root), which matters only with `fix_root=False`."""
    target_friction: float = 0.05
    """Joint friction coefficient of the target joint."""
    target_damping_revolute: float = 0.5
    """Passive damping of a target revolute joint (N m s / rad)."""
    target_damping_prismatic: float = 5.0
    """Passive damping of a target prismatic joint (N s / m)."""
    other_friction: float = 0.5
    """Joint friction of non-target joints when they are not frozen."""
    other_damping: float = 5.0
    """Passive damping of non-target joints when they are not frozen (SI units as above)."""
    hold_margin: float = 2.0
    """The target joint's static hold resists this times its gravity load at rest (`joint_hold`; 0: none)."""
    hold_max_force_n: float = 10.0
    """Cap on that hold: this force at the part (prismatic) or at its reach from the axis (revolute)."""
    hold_min_load: float = 1e-3
    """Gravity loads at rest under this (N or N m) get no hold: the part is at rest already."""
    hold_slip_fraction: float = 0.005
    """Stretch of the hold's spring at full effort, as a fraction of the joint's range."""
    static_friction: float = 1.0
    """Surface friction of the object's shapes, as ManiSkill's PartNet-Mobility builder sets."""
    dynamic_friction: float = 1.0


@dataclass
class LoadedObject:
    """An instance loaded into a scene, with handles on its target joint and link."""

    instance: Instance
    articulation: object
    """`mani_skill.utils.structs.Articulation`."""
    joint: object
    """`mani_skill.utils.structs.ArticulationJoint`: the target joint."""
    link: object
    """`mani_skill.utils.structs.Link`: the target joint's child (the moving part)."""
    joint_index: int
    """Index of the target joint in `articulation.qpos[:, ...]`."""
    lower: float
    """Target joint lower limit, SAPIEN units (rad, or m after scaling)."""
    upper: float
    rest_qpos: torch.Tensor
    """(dof,) joint values at rest: every joint at 0 clamped into its limits, the target at `lower`."""
    bounds: tuple[np.ndarray, np.ndarray]
    """(3,), (3,): rest-pose bounding box in the articulation's root frame, metres (after scaling)."""
    passive_damping: float
    """Damping of the target joint's passive drive (restored by `release_drive`)."""
    static_links: frozenset = frozenset()
    """Names of the links welded to the root by fixed joints only: the object's body."""
    reach: float = 0.0
    """Revolute: largest distance of the moving part's collision hulls from the axis (m); 0 for prismatic."""

    @property
    def range(self) -> float:
        return self.upper - self.lower


def _joint_range_si(instance: Instance) -> tuple[float, float]:
    s = instance.scale if instance.joint_kind == PRISMATIC else 1.0
    return instance.lower * s, instance.upper * s


def _target_damping(instance: Instance, physics: PhysicsConfig) -> float:
    return physics.target_damping_prismatic if instance.joint_kind == PRISMATIC else physics.target_damping_revolute


# ----------------------------------------------------------------------------- repaired copies


def _missing_texture_maps(obj_dir: Path) -> list[tuple[Path, str]]:
    """(mtl file, texture name) for every texture map an `.mtl` names that does not exist."""
    missing = []
    for mtl in sorted(obj_dir.glob("**/*.mtl")):
        for line in mtl.read_text(errors="replace").splitlines():
            m = TEXTURE_MAP.match(line)
            if m:
                name = m.group(2).split()[-1]  # options such as `-s 1 1 1` come before the file
                if not (mtl.parent / name).is_file():
                    missing.append((mtl, name))
    return missing


def cache_dir() -> Path:
    return Path(os.environ.get("AOT_CACHE_DIR", Path.home() / ".cache" / "aot_suite")).expanduser()


def repaired_copy(urdf: Path, cache: Path | None = None, *, drop_inertial: frozenset[str] = frozenset()) -> Path:
    """A loadable copy of the object folder of `urdf`; returns the copy's URDF.

    Its `.mtl` files name no texture map, and the links in `drop_inertial` lose their `<inertial>`
    (SAPIEN then computes their mass from the shapes). OBJ files are copied, other files (textures)
    symlinked. The copy lives under
    `cache` (default `cache_dir()`) and is reused while the source is unchanged.
    """
    import xml.etree.ElementTree as ET

    src = urdf.parent
    key = f"{src}:{urdf.stat().st_mtime_ns}:{sorted(drop_inertial)}"
    dst = (cache or cache_dir()) / "repaired" / f"{src.name}-{hashlib.sha1(key.encode()).hexdigest()[:10]}"
    if (dst / ".complete").exists():
        return dst / urdf.name
    if dst.exists():
        shutil.rmtree(dst)
    for path in src.rglob("*"):
        if path.is_dir():
            continue
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".mtl":
            kept = [line for line in path.read_text(errors="replace").splitlines() if not TEXTURE_MAP.match(line)]
            target.write_text("\n".join(kept) + "\n")
        elif path == urdf and drop_inertial:
            tree = ET.parse(urdf)
            for link in tree.getroot().findall("link"):
                if link.get("name") in drop_inertial and link.find("inertial") is not None:
                    link.remove(link.find("inertial"))
            tree.write(target)
        elif path.suffix.lower() == ".obj":
            # Copied, not linked: SAPIEN resolves a link before it looks up the OBJ's `mtllib`.
            shutil.copyfile(path, target)
        else:
            target.symlink_to(path.resolve())
    (dst / ".complete").touch()
    return dst / urdf.name


def _loadable_urdf(instance: Instance, model, cache: Path | None) -> Path:
    """`instance.urdf`, or a repaired copy where SAPIEN would fail on it (module docstring)."""
    missing = _missing_texture_maps(instance.urdf.parent)
    if missing:
        mtl, name = missing[0]
        warnings.warn(
            f"{instance.object_id}: {len(missing)} texture map(s) are missing (e.g. {name} named by {mtl.name}); "
            "loading it untextured. Re-download the object's images/ folder to get its textures.",
            stacklevel=3,
        )
    if model.invalid_inertial_links:
        warnings.warn(
            f"{instance.object_id}: links {sorted(model.invalid_inertial_links)} have an invalid <inertial>; "
            "their masses are recomputed from the collision shapes.",
            stacklevel=3,
        )
    if not missing and not model.invalid_inertial_links:
        return instance.urdf
    return repaired_copy(instance.urdf, cache, drop_inertial=model.invalid_inertial_links)


# ------------------------------------------------------------------------------------- physics


def _shape_area(shape) -> float:
    """Surface area of one collision shape, m^2 (scale included)."""
    from sapien import physx

    if isinstance(shape, physx.PhysxCollisionShapeConvexMesh):
        v = np.asarray(shape.get_vertices(), dtype=np.float64) * np.asarray(shape.get_scale(), dtype=np.float64)
        t = np.asarray(shape.get_triangles(), dtype=np.int64)
        return float(0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1).sum())
    if isinstance(shape, physx.PhysxCollisionShapeBox):
        x, y, z = np.asarray(shape.half_size, dtype=np.float64)
        return float(8 * (x * y + y * z + z * x))
    if isinstance(shape, physx.PhysxCollisionShapeSphere):
        return float(4 * np.pi * shape.radius**2)
    if isinstance(shape, (physx.PhysxCollisionShapeCapsule, physx.PhysxCollisionShapeCylinder)):
        r, h = shape.radius, shape.half_length
        return float(2 * np.pi * r * 2 * h + (4 if isinstance(shape, physx.PhysxCollisionShapeCapsule) else 2) * np.pi * r**2)
    return 0.0


def _set_link_mass(body, loader_density: float, physics: PhysicsConfig, cap: float) -> None:
    """Replace SAPIEN's solid-hull mass of one physx link by a shell mass (module docstring)."""
    solid_mass = float(body.mass)
    if not body.collision_shapes or solid_mass <= 0:
        return
    volume = solid_mass / loader_density
    area = sum(_shape_area(s) for s in body.collision_shapes)
    mass = min(physics.solid_density_kg_m3 * volume, physics.areal_density_kg_m2 * area / 2)
    mass = float(np.clip(mass, physics.min_link_mass_kg, cap))
    body.set_mass(mass)
    body.set_inertia(np.asarray(body.inertia, dtype=np.float32) * (mass / solid_mass))


def _static_links(model) -> set[str]:
    """Links welded to the root by fixed joints only (the object's body)."""
    static, grew = {model.root}, True
    while grew:
        grew = False
        for j in model.joints:
            if j.type == "fixed" and j.parent in static and j.child not in static:
                static.add(j.child)
                grew = True
    return static


def exclude_from_object_collisions(actor) -> None:
    """Make an actor (e.g. the ground) ignore every object loaded by `load_articulation`.

    Only for fixed objects (`fix_root=True`): a free object would fall through an excluded ground.
    """
    actor.set_collision_group_bit(group=2, bit_idx=OBJECT_COLLISION_BIT, bit=1)


# ------------------------------------------------------------------------------------- loading


def load_articulation(
    scene,
    instance: Instance,
    *,
    fix_root: bool = True,
    name: str | None = None,
    initial_pose: sapien.Pose | None = None,
    freeze_other_joints: bool = True,
    physics: PhysicsConfig = PhysicsConfig(),
    cache: Path | None = None,
) -> LoadedObject:
    """Load `instance` into a ManiSkill scene, physics-ready, with its target joint at 0 (closed).

    Args:
        scene: a `mani_skill.envs.scene.ManiSkillScene` (e.g. `env.scene` inside `_load_scene`).
        instance: what to load (from `aot_envs.assets.list_instances`).
        fix_root: fix the object's root link in the world (as cabinets are).
        name: articulation name; defaults to the instance key.
        initial_pose: root pose; defaults to standing on z = 0 (see `LoadedObject.bounds`).
        freeze_other_joints: make every joint but the target one fixed at its rest value.
        physics: masses, joint friction and damping (module docstring).
        cache: writable folder for repaired copies (default `cache_dir()`).
    """
    model, lo, hi = read_urdf_cached(instance.urdf)
    urdf = _loadable_urdf(instance, model, cache)
    lo, hi = lo * instance.scale, hi * instance.scale
    urdf_joints = {j.name: j for j in model.joints}
    loader = scene.create_urdf_loader()
    loader.name = name or instance.key
    loader.scale = instance.scale
    loader.fix_root_link = fix_root
    loader.load_multiple_collisions_from_file = True
    loader.set_density(1000.0)  # known density, so that the hull volume can be read back from the mass
    loader.set_material(physics.static_friction, physics.dynamic_friction, 0.0)
    builders = loader.parse(str(urdf))["articulation_builders"]
    if len(builders) != 1:
        raise ValueError(f"{instance.urdf}: expected one articulation, the URDF holds {len(builders)}; fix its joint tree")
    builder = builders[0]
    lower, upper = _joint_range_si(instance)
    found = False
    for link_builder in builder.link_builders:
        record = link_builder.joint_record
        if record.name == instance.joint:
            found = True
            if record.joint_type == "revolute":  # SAPIEN's name for an unlimited (continuous) joint
                record.joint_type = "revolute_unwrapped"
            record.limits = [[lower, upper]]
        elif freeze_other_joints and record.joint_type in ("revolute", "revolute_unwrapped", "prismatic"):
            record.joint_type, record.limits = "fixed", []
        elif record.joint_type == "revolute":
            record.joint_type, record.limits = "revolute_unwrapped", [[0.0, np.pi / 2]]
    if not found:
        raise ValueError(f"{instance.urdf} has no joint {instance.joint!r}; re-index the dataset")
    if initial_pose is None:
        center = (lo + hi) / 2
        initial_pose = sapien.Pose(p=[-center[0], -center[1], -lo[2]])
    builder.initial_pose = initial_pose
    articulation = builder.build(name=loader.name)

    static = _static_links(model)
    for link in articulation.links:
        if link.name not in model.inertial_links:  # a URDF that gives inertia knows better
            cap = physics.max_base_mass_kg if link.name in static else physics.max_link_mass_kg
            for body in link._objs:
                _set_link_mass(body, 1000.0, physics, cap)
        link.set_collision_group_bit(group=2, bit_idx=OBJECT_COLLISION_BIT, bit=1)

    names = [j.name for j in articulation.active_joints]
    joint_index = names.index(instance.joint)
    for i, joint in enumerate(articulation.active_joints):
        given = urdf_joints.get(joint.name)
        if i == joint_index:
            friction, damping = physics.target_friction, _target_damping(instance, physics)
        else:
            friction, damping = physics.other_friction, physics.other_damping
        # <dynamics> given in the URDF (the procedural set writes them) win over the defaults.
        if given is not None and given.friction is not None:
            friction = given.friction
        if given is not None and given.damping is not None:
            damping = given.damping
        joint.set_friction(friction)
        joint.set_drive_properties(0.0, damping)

    limits = articulation.get_qlimits()[0]  # (dof, 2)
    rest = torch.clamp(torch.zeros(len(names)), limits[:, 0], limits[:, 1])
    rest[joint_index] = lower
    loaded = LoadedObject(
        instance=instance,
        articulation=articulation,
        joint=articulation.active_joints[joint_index],
        link=articulation.links_map[instance.link],
        joint_index=joint_index,
        lower=lower,
        upper=upper,
        rest_qpos=rest,
        bounds=(lo, hi),
        passive_damping=float(articulation.active_joints[joint_index].damping[0]),
        static_links=frozenset(static),
    )
    if instance.joint_kind != PRISMATIC:
        loaded.reach = float(np.linalg.norm(_joint_frame_points(loaded)[:, 1:], axis=1).max())
    set_open_fraction(loaded, 0.0)
    return loaded


# ------------------------------------------------------------------------------------- helpers


def set_open_fraction(obj: LoadedObject, fraction: float | torch.Tensor) -> None:
    """Teleport the target joint to `fraction` of its range (0 = lower limit) and the others to rest.

    `fraction`: a float, or a (B,) tensor with one value per sub-scene. Velocities are zeroed.
    """
    art = obj.articulation
    qpos = obj.rest_qpos.to(art.qpos.device).repeat(art.qpos.shape[0], 1)
    f = torch.as_tensor(fraction, dtype=qpos.dtype, device=qpos.device)
    qpos[:, obj.joint_index] = obj.lower + f * obj.range
    art.set_qpos(qpos)
    art.set_qvel(torch.zeros_like(qpos))


def open_fraction(obj: LoadedObject) -> torch.Tensor:
    """(B,) the target joint's value as a fraction of its range (0 = lower limit, 1 = upper)."""
    return (obj.articulation.qpos[:, obj.joint_index] - obj.lower) / obj.range


def _joint_frame_points(obj: LoadedObject) -> np.ndarray:
    """(N, 3) collision-hull vertices of the target link in the joint frame (x = joint axis)."""
    from sapien import physx

    body, joint = obj.link._objs[0], obj.joint._objs[0]
    to_joint = joint.pose_in_child.inv().to_transformation_matrix()
    points = [np.zeros((1, 3))]
    for shape in body.collision_shapes:
        if isinstance(shape, physx.PhysxCollisionShapeConvexMesh):
            v = np.asarray(shape.get_vertices(), dtype=np.float64) * np.asarray(shape.get_scale(), dtype=np.float64)
            m = to_joint @ shape.local_pose.to_transformation_matrix()
            points.append(v @ m[:3, :3].T + m[:3, 3])
    return np.concatenate(points)


def effective_inertia(obj: LoadedObject) -> float:
    """Inertia the target joint drives: the link's mass (prismatic) or its moment about the axis (kg m^2).

    The target link alone is counted (its children are usually frozen small parts).
    """
    body, joint = obj.link._objs[0], obj.joint._objs[0]
    mass = float(body.mass)
    if obj.instance.joint_kind == PRISMATIC:
        return mass
    com = body.cmass_local_pose
    rot = com.to_transformation_matrix()[:3, :3]
    inertia_link = rot @ np.diag(np.asarray(body.inertia, dtype=np.float64)) @ rot.T
    axis_pose = joint.pose_in_child.to_transformation_matrix()
    axis, pivot = axis_pose[:3, 0], axis_pose[:3, 3]
    offset = com.p - pivot
    offset_perp = offset - (offset @ axis) * axis
    return float(axis @ inertia_link @ axis + mass * offset_perp @ offset_perp)


def drive_to_fraction(obj: LoadedObject, fraction: float, *, max_force_n: float = 40.0) -> None:
    """Drive the target joint towards `fraction` of its range with a PD drive (for checks and oracles).

    The drive pushes as a gripper would: at most `max_force_n` newtons at the part (prismatic), or
    that force times the part's reach from the axis (revolute). It saturates at 5% of the range
    from the target and is critically damped for the part's inertia. Step the target along a ramp
    to keep speeds low (`set_drive_fraction` moves only the target). Undo with `release_drive`.
    """
    effort = max_force_n if obj.instance.joint_kind == PRISMATIC else max_force_n * max(obj.reach, 0.02)
    stiffness = effort / (0.05 * obj.range)
    damping = 2.0 * np.sqrt(stiffness * effective_inertia(obj))
    obj.joint.set_drive_properties(stiffness, damping, force_limit=effort)
    obj.joint.set_drive_target(obj.lower + fraction * obj.range)


def set_drive_fraction(obj: LoadedObject, fraction: float) -> None:
    """Move the target of a drive set by `drive_to_fraction` (cheap: one call per sub-scene)."""
    for joint in obj.joint._objs:
        joint.set_drive_target(obj.lower + fraction * obj.range)


def release_drive(obj: LoadedObject) -> None:
    """Back to the passive target joint of `load_articulation` (no stiffness, its damping only)."""
    obj.joint.set_drive_properties(0.0, obj.passive_damping)


def make_cpu_scene(*, sim_freq: int = 100, render: bool = False):
    """A bare one-sub-scene ManiSkill scene on the CPU physx backend (for checks, benches and tools).

    With `render=True` it also gets a SAPIEN CPU render system (needed to touch visual materials or
    take pictures). Environments use their own `env.scene` instead.
    """
    from mani_skill.envs.scene import ManiSkillScene
    from mani_skill.envs.utils.system.backend import parse_sim_and_render_backend
    from sapien import physx

    backend = parse_sim_and_render_backend("physx_cpu", "sapien_cpu" if render else "none")
    px = physx.PhysxCpuSystem()
    px.timestep = 1.0 / sim_freq
    systems = [px]
    if render:
        systems.append(sapien.render.RenderSystem(backend.render_device))
    return ManiSkillScene([sapien.Scene(systems=systems)], device=torch.device("cpu"), backend=backend)


def unload_articulation(scene, obj: LoadedObject) -> None:
    """Remove a loaded object from a scene (for tools and tests that reuse one scene).

    Environments rebuild their scenes on reconfiguration instead.
    """
    for link in obj.articulation.links:
        for body in link._objs:
            body.entity.scene.remove_entity(body.entity)
    scene.remove_from_state_dict_registry(obj.articulation)
    scene.articulations.pop(obj.articulation.name, None)
