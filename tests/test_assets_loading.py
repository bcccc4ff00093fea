"""Physics-ready loading, checked with SAPIEN's CPU physics.

Every target joint must move through its range when driven (>= 90% after 2 s, no NaN, bounded link
speeds), on the dev PartNet-Mobility objects (skipped with a reason where absent), on every object
of the procedural test split (skipped while the generator is missing) and on a toy object.
One scene is reused; each object is unloaded after its check.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import sapien
import torch

from aot_envs.assets import loading
from aot_envs.assets import partnet_mobility as pm
from test_partnet_index import DEV_DIR, DEV_TRUTH, needs_dev, write_toy_object

SIM_FREQ = 100
MAX_LINEAR_SPEED = 10.0  # m/s: a door's edge swung open in about a second moves at ~2 m/s
MAX_ANGULAR_SPEED = 30.0  # rad/s


@pytest.fixture(scope="module")
def scene():
    return loading.make_cpu_scene(sim_freq=SIM_FREQ)


def drive_open(scene, obj: loading.LoadedObject, seconds: float = 2.0) -> dict:
    """Ramp the drive target from closed to open over the first half, hold it; record speeds."""
    steps = int(seconds * SIM_FREQ)
    bodies = [body for link in obj.articulation.links for body in link._objs]
    v_max = w_max = 0.0
    finite = True
    loading.drive_to_fraction(obj, 0.0)
    for step in range(steps):
        loading.set_drive_fraction(obj, min(1.0, (step + 1) / (steps / 2)))
        scene.step()
        if step % 4:
            continue  # speeds every 4 steps: an explosion lasts longer than that
        v = np.array([b.linear_velocity for b in bodies])
        w = np.array([b.angular_velocity for b in bodies])
        finite &= bool(np.isfinite(v).all() and np.isfinite(w).all())
        v_max = max(v_max, float(np.linalg.norm(v, axis=1).max()))
        w_max = max(w_max, float(np.linalg.norm(w, axis=1).max()))
    fraction = float(loading.open_fraction(obj)[0])
    loading.release_drive(obj)
    return {"fraction": fraction, "v_max": v_max, "w_max": w_max, "finite": finite and np.isfinite(fraction)}


def check_moves(scene, instance, **load_kwargs) -> str | None:
    """Load, drive open and unload one instance; the failure as text, or None."""
    obj = loading.load_articulation(scene, instance, name=f"check-{instance.key}", **load_kwargs)
    try:
        assert float(loading.open_fraction(obj)[0]) == pytest.approx(0.0, abs=1e-6)
        r = drive_open(scene, obj)
    finally:
        loading.unload_articulation(scene, obj)
    ok = r["finite"] and r["fraction"] >= 0.9 and r["v_max"] < MAX_LINEAR_SPEED and r["w_max"] < MAX_ANGULAR_SPEED
    return None if ok else f"{instance.key}: {r}"


def push(scene, obj: loading.LoadedObject, force_n: float, seconds: float) -> None:
    """Push the moving part at its centre of mass along its opening direction."""
    body, joint = obj.link._objs[0], obj.joint._objs[0]
    for _ in range(int(seconds * SIM_FREQ)):
        frame = joint.get_global_pose().to_transformation_matrix()
        axis, pivot = frame[:3, 0], frame[:3, 3]
        com = (body.entity_pose * body.cmass_local_pose).p
        if obj.instance.joint_kind == "prismatic":
            direction = axis
        else:
            direction = np.cross(axis, com - pivot)
            direction /= np.linalg.norm(direction)
        body.add_force_at_point(force_n * direction, com)
        scene.step()


@pytest.fixture(scope="module")
def dev_index():
    if not DEV_DIR.is_dir():
        pytest.skip(f"PartNet-Mobility dev objects not found at {DEV_DIR} (set AOT_DEV_DATA)")
    return {i.key: i for i in pm.index_dataset(DEV_DIR).instances}


# ------------------------------------------------------------------------------------- dev data


@needs_dev
@pytest.mark.parametrize("key", sorted(f"{o}:{j}" for o, j in DEV_TRUTH))
def test_dev_target_joint_moves_through_its_range(scene, dev_index, key):
    assert check_moves(scene, dev_index[key]) is None


@needs_dev
def test_dev_limits_masses_and_placement(scene, dev_index):
    inst = dev_index["19179:joint_0"]  # a drawer SAPIEN would fill as a 336 kg solid
    obj = loading.load_articulation(scene, inst, name="masses")
    try:
        physics = loading.PhysicsConfig()
        for link in obj.articulation.links[1:]:  # links[0] is the shapeless `base`
            assert physics.min_link_mass_kg <= float(link.mass[0]) <= physics.max_base_mass_kg
        assert float(obj.link.mass[0]) <= physics.max_link_mass_kg
        # Prismatic limits are scaled with the object; only the target joint stays movable.
        assert obj.articulation.max_dof == 1
        np.testing.assert_allclose(obj.articulation.get_qlimits()[0, 0].numpy(), [0.0, inst.scale * 1.0], rtol=1e-5)
        # The object stands on z = 0, centred on the z axis.
        lo, hi = obj.bounds
        p = obj.articulation.pose.p[0].numpy()
        assert lo[2] + p[2] == pytest.approx(0.0, abs=1e-5)
        np.testing.assert_allclose((lo + hi)[:2] / 2 + p[:2], 0.0, atol=1e-5)
        assert float(np.max(hi - lo)) == pytest.approx(0.9, rel=0.01)  # a table is 0.9 m
    finally:
        loading.unload_articulation(scene, obj)


@needs_dev
@pytest.mark.parametrize("key", ["40147:joint_0", "40147:joint_1", "9128:joint_1"])
def test_dev_parts_resist_a_touch_and_yield_to_a_pull(scene, dev_index, key):
    obj = loading.load_articulation(scene, dev_index[key], name=f"touch-{key}")
    try:
        push(scene, obj, force_n=2.0, seconds=0.2)  # a light touch, then let go
        push(scene, obj, force_n=0.0, seconds=0.8)
        assert float(loading.open_fraction(obj)[0]) < 0.05
        loading.set_open_fraction(obj, 0.0)
        push(scene, obj, force_n=30.0, seconds=1.0)  # a gripper's pull
        assert float(loading.open_fraction(obj)[0]) > 0.3
    finally:
        loading.unload_articulation(scene, obj)


@needs_dev
def test_dev_other_joints_frozen_or_held_at_rest(scene, dev_index):
    inst = dev_index["7128:joint_0"]  # microwave door; a button and three continuous joints
    frozen = loading.load_articulation(scene, inst, name="frozen")
    free = loading.load_articulation(scene, inst, name="free", freeze_other_joints=False)
    try:
        assert frozen.articulation.max_dof == 1
        assert free.articulation.max_dof == 5
        limits = free.articulation.get_qlimits()[0]
        assert torch.isfinite(limits).all()  # continuous joints got the finite range
        loading.set_open_fraction(free, 0.5)
        qpos = free.articulation.qpos[0]
        assert float(loading.open_fraction(free)[0]) == pytest.approx(0.5, abs=1e-5)
        others = [i for i in range(5) if i != free.joint_index]
        # Others at 0, clamped into their limits (the button's range starts above 0).
        torch.testing.assert_close(qpos[others], torch.clamp(torch.zeros(4), limits[others, 0], limits[others, 1]))
    finally:
        loading.unload_articulation(scene, frozen)
        loading.unload_articulation(scene, free)


# ---------------------------------------------------------------------------------- procedural


def test_procedural_test_split_loads_and_moves(scene):
    try:
        from aot_envs.assets.procedural import generate_split  # noqa: F401
    except ImportError as e:
        pytest.skip(f"the procedural generator is not available yet ({e})")
    from aot_envs.assets.sources import list_instances

    instances = list_instances(source="procedural", split="test")
    assert instances and all(i.scale == 1.0 for i in instances)
    failures = [f for f in (check_moves(scene, inst) for inst in instances) if f]
    assert not failures, f"{len(failures)} of {len(instances)} joints failed:\n" + "\n".join(failures[:20])


def test_urdf_inertia_and_dynamics_are_kept(scene):
    try:
        from aot_envs.assets.sources import list_instances

        inst = list_instances(source="procedural", split="test")[0]
    except ImportError as e:
        pytest.skip(f"the procedural generator is not available yet ({e})")
    model = pm.read_urdf(inst.urdf)
    assert inst.link in model.inertial_links
    mass = float(ET.parse(inst.urdf).getroot().find(f"link[@name='{inst.link}']/inertial/mass").get("value"))
    joint = next(j for j in model.joints if j.name == inst.joint)
    obj = loading.load_articulation(scene, inst, name="inertia")
    try:
        assert float(obj.link.mass[0]) == pytest.approx(mass, rel=1e-4)
        if joint.damping is not None:
            assert obj.passive_damping == pytest.approx(joint.damping, rel=1e-4)
    finally:
        loading.unload_articulation(scene, obj)


# ------------------------------------------------------------------------------------- toy data


@pytest.mark.parametrize("joint_type", ["revolute", "prismatic", "continuous"])
def test_toy_joint_moves(scene, tmp_path, joint_type):
    write_toy_object(tmp_path, joint_type=joint_type, limits=(0.0, 1.0))
    (inst,) = pm.index_dataset(tmp_path).instances
    assert check_moves(scene, inst) is None


def test_missing_texture_loads_untextured_with_a_warning(tmp_path):
    write_toy_object(tmp_path / "data", missing_texture=True)
    (inst,) = pm.index_dataset(tmp_path / "data").instances
    render_scene = loading.make_cpu_scene(render=True)

    def materials(articulation):
        shapes = [s for link in articulation.links for per_scene in link.render_shapes for s in per_scene]
        return [p.material.base_color_texture for s in shapes for p in s.parts]

    # Loaded as it is, SAPIEN fails on the missing texture as soon as the material is touched.
    loader = render_scene.create_urdf_loader()
    loader.name = "raw"
    builder = loader.parse(str(inst.urdf))["articulation_builders"][0]
    builder.initial_pose = sapien.Pose()
    raw = builder.build(name="raw")
    with pytest.raises(RuntimeError, match="No such file"):
        materials(raw)
    with pytest.warns(UserWarning, match="texture map.*missing.*untextured"):
        obj = loading.load_articulation(render_scene, inst, cache=tmp_path / "cache")
    assert materials(obj.articulation) and all(t is None for t in materials(obj.articulation))
    (copy,) = (tmp_path / "cache" / "repaired").iterdir()
    assert "map_Kd" not in (copy / "textured_objs" / "m.mtl").read_text()
    # The source is untouched and the copy is reused.
    assert "map_Kd" in (inst.urdf.parent / "textured_objs" / "m.mtl").read_text()
    assert loading.repaired_copy(inst.urdf, tmp_path / "cache") == copy / "mobility.urdf"


def test_invalid_urdf_inertia_is_recomputed(scene, tmp_path):
    obj_dir = write_toy_object(tmp_path / "data")
    urdf = (obj_dir / "mobility.urdf").read_text()
    # An inertia rounded to zero on one axis, as a writer with too few digits produces.
    inertial = '<inertial><mass value="0.2"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="0"/></inertial>'
    (obj_dir / "mobility.urdf").write_text(urdf.replace('<link name="link_0">', f'<link name="link_0">{inertial}'))
    index = pm.index_dataset(tmp_path / "data")
    assert any("invalid <inertial>" in p.reason and not p.skipped for p in index.problems)
    (inst,) = index.instances
    with pytest.warns(UserWarning, match="invalid <inertial>"):
        assert check_moves(scene, inst, cache=tmp_path / "cache") is None


# ------------------------------------------------------------------------------------ joint hold


def _procedural(key: str):
    try:
        from aot_envs.assets.sources import list_instances

        return next(i for i in list_instances(source="procedural", split="test") if i.key == key)
    except (ImportError, StopIteration) as e:
        pytest.skip(f"procedural instance {key} not available ({e})")


GRAVITY_OPENS = "proc_Window_100003:joint_0"  # a tilt sash whose closed pose leans out: it fell 10% open
GRAVITY_CLOSES = "proc_Window_100006:joint_0"  # a sash that slides up
NEUTRAL = "proc_Window_100004:joint_0"  # a casement on a vertical hinge


def settle(scene, obj, hold, seconds: float, substeps: int = 5) -> float:
    """Step untouched, updating the hold once per `substeps` (a control step); the open fraction after."""
    for step in range(int(seconds * SIM_FREQ)):
        if hold is not None and step % substeps == 0:
            hold.update()
        scene.step()
    return float(loading.open_fraction(obj)[0])


def test_gravity_load_at_rest_and_which_joints_get_a_hold(scene):
    from aot_envs.assets import joint_hold

    for key, sign in ((GRAVITY_OPENS, 1), (GRAVITY_CLOSES, -1), (NEUTRAL, 0)):
        obj = loading.load_articulation(scene, _procedural(key), name=f"load-{key}")
        try:
            load = joint_hold.rest_gravity_load(obj)
            if sign == 0:
                assert abs(load) < 1e-3
            else:
                assert np.sign(load) == sign and abs(load) > 0.1, (key, load)
            hold = joint_hold.for_object(obj)
            assert (hold is not None) == (sign > 0)
            if hold is not None:
                assert hold.effort == pytest.approx(loading.PhysicsConfig().hold_margin * load, rel=1e-6)
            assert joint_hold.for_object(obj, gpu=True) is None
        finally:
            loading.unload_articulation(scene, obj)


def test_hold_keeps_a_part_gravity_would_open_and_slips_under_more_than_its_effort(scene):
    from aot_envs.assets import joint_hold

    obj = loading.load_articulation(scene, _procedural(GRAVITY_OPENS), name="hold")
    try:
        free = settle(scene, obj, None, seconds=2.0)
        assert free > 0.03  # the defect: untouched, the sash tilts open
        loading.set_open_fraction(obj, 0.0)
        hold = joint_hold.for_object(obj)
        held = settle(scene, obj, hold, seconds=2.0)
        assert held < hold.slip / obj.range  # stretched less than the spring's slip, and no creep
        assert settle(scene, obj, hold, seconds=1.0) == pytest.approx(held, abs=1e-4)
        # A hold weaker than gravity's load slips: the anchor drags along.
        loading.set_open_fraction(obj, 0.0)
        weak = joint_hold.JointHold(obj, effort=0.5 * joint_hold.rest_gravity_load(obj), slip=hold.slip)
        weak.reset()
        assert settle(scene, obj, weak, seconds=2.0) > 0.03
    finally:
        loading.release_drive(obj)
        loading.unload_articulation(scene, obj)


def test_held_part_yields_to_a_pull_and_stays_where_it_is_left(scene):
    from aot_envs.assets import joint_hold

    obj = loading.load_articulation(scene, _procedural(GRAVITY_OPENS), name="pull")
    try:
        hold = joint_hold.for_object(obj)
        for _ in range(3):  # a gripper's pull, one control step at a time
            hold.update()
            push(scene, obj, force_n=30.0, seconds=0.05)
        pulled = float(loading.open_fraction(obj)[0])
        assert pulled > 0.2
        # Let go: it coasts a little, then stops (without the hold it swings back past 0%).
        left = settle(scene, obj, hold, seconds=1.0)
        assert abs(left - pulled) < 0.1
        assert settle(scene, obj, hold, seconds=0.5) == pytest.approx(left, abs=1e-3)
    finally:
        loading.release_drive(obj)
        loading.unload_articulation(scene, obj)
