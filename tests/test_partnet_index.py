"""The index reader on real PartNet-Mobility objects and on deliberately broken folders.

The dev objects live in `../shared/partnet_mobility_dev` (research-only: never copied into this
repo); tests that need them skip with a reason where that folder is absent. Broken folders are
written into `tmp_path` by `write_toy_object`, which `test_assets_loading.py` reuses.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aot_envs.assets import partnet_mobility as pm
from aot_envs.assets.sources import DEV_DATASET_DIR as DEV_DIR
from aot_envs.assets.sources import list_instances
from aot_envs.tasks import category_size

needs_dev = pytest.mark.skipif(
    not DEV_DIR.is_dir(), reason=f"PartNet-Mobility dev objects not found at {DEV_DIR} (set AOT_DEV_DATA)"
)

# The truth table of ../shared/partnet_mobility_dev/README.md: (object, joint) -> task.
DEV_TRUTH = {
    ("40147", "joint_0"): "OpenCabinetDoor",
    ("40147", "joint_1"): "OpenCabinetDrawer",
    ("45940", "joint_0"): "OpenCabinetDoor",
    ("45940", "joint_1"): "OpenCabinetDoor",
    ("45940", "joint_2"): "OpenCabinetDrawer",
    ("9128", "joint_1"): "OpenDoor",
    ("9128", "joint_2"): "OpenDoor",
    ("100015", "joint_0"): "LiftKitchenPotLid",
    ("7128", "joint_0"): "OpenMicrowaveDoor",
    ("7128", "joint_1"): "OpenAnyPart",  # the button
    ("7128", "joint_2"): "OpenAnyPart",  # knob (continuous)
    ("7128", "joint_3"): "OpenAnyPart",  # knob (continuous)
    ("7128", "joint_4"): "OpenAnyPart",  # the turntable (continuous)
    ("19179", "joint_0"): "OpenTableDrawer",
    ("19179", "joint_1"): "OpenTableDrawer",
    ("22433", "joint_0"): "OpenTableDoor",
    ("22433", "joint_1"): "OpenTableDoor",
    ("22433", "joint_2"): "OpenTableDoor",
    ("102872", "joint_0"): "ToggleSwitch",
    ("100448", "joint_0"): "FlipBucketHandle",
}

BOX_FACES = [(1, 3, 2), (1, 4, 3), (5, 6, 7), (5, 7, 8), (1, 2, 6), (1, 6, 5),
             (2, 3, 7), (2, 7, 6), (3, 4, 8), (3, 8, 7), (4, 1, 5), (4, 5, 8)]


def box_obj(lo, hi, mtl: str | None = None) -> str:
    """OBJ text of an axis-aligned box from `lo` to `hi` (one `o` block)."""
    corners = [(x, y, z) for z in (lo[2], hi[2]) for (x, y) in ((lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]))]
    head = [f"mtllib {mtl}", "o box", "usemtl m0"] if mtl else ["o box"]
    return "\n".join(head + [f"v {x} {y} {z}" for x, y, z in corners] + [f"f {a} {b} {c}" for a, b, c in BOX_FACES]) + "\n"


def write_toy_object(
    root: Path,
    object_id: str = "toy",
    *,
    category: str = "StorageFurniture",
    joint_type: str = "revolute",
    semantic: str = "rotation_door",
    limits: tuple[float, float] = (0.0, 1.5),
    semantics_file: bool = True,
    missing_mesh: bool = False,
    missing_texture: bool = False,
    size: float = 2.0,
) -> Path:
    """A two-link object in the PartNet-Mobility layout: a body box and a door panel on a joint.

    The body is a `size`-metre cube (URDF units) centred at the origin; the door is a thin panel on
    its +x face, hinged (or sliding) on the z axis through (size/2, -size/2, 0). Joint origins and
    visual origins cancel at q = 0, as in PartNet-Mobility.
    """
    obj = root / object_id
    (obj / "textured_objs").mkdir(parents=True)
    h = size / 2
    mtl = "m.mtl" if missing_texture else None
    (obj / "textured_objs" / "body.obj").write_text(box_obj((-h, -h, -h), (h, h, h), mtl))
    (obj / "textured_objs" / "door.obj").write_text(box_obj((h, -h, -h), (h + 0.05 * size, h, h), mtl))
    if missing_texture:
        (obj / "textured_objs" / "m.mtl").write_text("newmtl m0\nKd 0.6 0.5 0.4\nmap_Kd ../images/texture_0.jpg\n")
    door_mesh = "textured_objs/absent.obj" if missing_mesh else "textured_objs/door.obj"
    pivot = (h, -h, 0.0)
    limit = f'<limit lower="{limits[0]}" upper="{limits[1]}"/>' if joint_type != "continuous" else ""
    axis = "0 0 1" if joint_type != "prismatic" else "1 0 0"

    def link(name, mesh, origin="0 0 0"):
        geometry = f'<origin xyz="{origin}"/><geometry><mesh filename="{mesh}"/></geometry>'
        return f'<link name="{name}"><visual>{geometry}</visual><collision>{geometry}</collision></link>'

    neg = " ".join(str(-v) for v in pivot)
    (obj / "mobility.urdf").write_text(
        f"""<?xml version="1.0" ?>
<robot name="{object_id}">
  <link name="base"/>
  {link("link_0", door_mesh, neg)}
  <joint name="joint_0" type="{joint_type}">
    <origin xyz="{' '.join(map(str, pivot))}"/><axis xyz="{axis}"/>
    <child link="link_0"/><parent link="link_1"/>{limit}
  </joint>
  {link("link_1", "textured_objs/body.obj")}
  <joint name="joint_1" type="fixed"><origin rpy="1.570796326794897 0 -1.570796326794897" xyz="0 0 0"/>
    <child link="link_1"/><parent link="base"/></joint>
</robot>
"""
    )
    (obj / "meta.json").write_text(json.dumps({"model_cat": category}))
    if semantics_file:
        kind = "slider" if joint_type == "prismatic" else "hinge"
        (obj / "semantics.txt").write_text(f"link_0 {kind} {semantic}\nlink_1 heavy furniture_body\n")
    return obj


# ------------------------------------------------------------------------------------- dev data


@needs_dev
def test_dev_objects_give_exactly_the_truth_table():
    index = pm.index_dataset(DEV_DIR)
    found = {(i.object_id, i.joint): i.task for i in index.instances}
    assert found == DEV_TRUTH
    assert index.n_objects == 9
    assert not [p for p in index.problems if p.skipped]
    # Every instance's link is its joint's child and carries the semantics.txt label.
    by_key = {i.key: i for i in index.instances}
    assert by_key["40147:joint_0"].semantic == "rotation_door" and by_key["40147:joint_0"].link == "link_0"
    assert by_key["7128:joint_2"].semantic == "knob"


@needs_dev
def test_dev_messy_joints_keep_their_ranges():
    by_key = {i.key: i for i in pm.index_dataset(DEV_DIR).instances}
    # Continuous knobs get the documented finite range.
    assert (by_key["7128:joint_2"].lower, by_key["7128:joint_2"].upper) == pm.CONTINUOUS_RANGE
    assert by_key["7128:joint_2"].joint_kind == "revolute"
    # Nonzero lower limits are kept as written.
    assert by_key["100448:joint_0"].lower == pytest.approx(-2.249380339970292)
    assert by_key["7128:joint_1"].lower == pytest.approx(0.004)
    # 9128's frame is frozen with a fixed joint: it is no instance.
    assert not [i for i in by_key.values() if i.object_id == "9128" and i.link == "link_0"]


@needs_dev
def test_dev_scale_normalises_largest_extent_to_category_size():
    index = pm.index_dataset(DEV_DIR)
    scales = {i.object_id: (i.scale, i.category) for i in index.instances}
    for object_id, (scale, category) in scales.items():
        lo, hi = pm.rest_bounds(pm.read_urdf(DEV_DIR / object_id / "mobility.urdf"))
        assert float(np.max(hi - lo)) * scale == pytest.approx(category_size(category), rel=0.01), object_id
    # Our forward kinematics agrees with the dataset's own bounding_box.json (no disagreement note).
    assert not [p for p in index.problems if "bounding_box" in p.reason]


@needs_dev
def test_dev_bounds_are_z_up_and_contain_mesh_scale():
    # 100015 scales its meshes by 0.2; its bounding_box.json spans 1.82 raw units.
    lo, hi = pm.rest_bounds(pm.read_urdf(DEV_DIR / "100015" / "mobility.urdf"))
    assert float(np.max(hi - lo)) == pytest.approx(0.2 * 1.809158, rel=0.01)
    # 9128 is a door: the base joint turns PartNet's y-up meshes z-up, and a door is thin in x.
    lo, hi = pm.rest_bounds(pm.read_urdf(DEV_DIR / "9128" / "mobility.urdf"))
    assert np.argmin(hi - lo) == 0


@needs_dev
def test_partnet_source_filters_tasks():
    doors = list_instances(source="partnet", dataset_dir=DEV_DIR, task="AOT/OpenCabinetDoor-v0")
    assert sorted(i.key for i in doors) == ["40147:joint_0", "45940:joint_0", "45940:joint_1"]
    assert len(list_instances(source="partnet", dataset_dir=DEV_DIR)) == len(DEV_TRUTH)
    with pytest.raises(ValueError, match="no instance of task OpenWindow"):
        list_instances(source="partnet", dataset_dir=DEV_DIR, task="OpenWindow")
    with pytest.raises(KeyError, match="unknown task"):
        list_instances(source="partnet", dataset_dir=DEV_DIR, task="OpenTheFridge")


# ---------------------------------------------------------------------------------- toy folders


def test_forward_kinematics_places_links(tmp_path):
    write_toy_object(tmp_path, size=2.0)
    lo, hi = pm.rest_bounds(pm.read_urdf(tmp_path / "toy" / "mobility.urdf"))
    # In the body frame the body spans [-1, 1]^3 and the door x in [1, 1.1] (the door's joint origin
    # and visual origin cancel). The base joint's rpy (pi/2, 0, -pi/2) then rotates the whole box.
    rot = pm._rpy_matrix(math.pi / 2, 0.0, -math.pi / 2)
    corners = np.array([[x, y, z] for x in (-1, 1.1) for y in (-1, 1) for z in (-1, 1)]) @ rot.T
    np.testing.assert_allclose(lo, corners.min(0), atol=1e-9)
    np.testing.assert_allclose(hi, corners.max(0), atol=1e-9)


def test_rpy_matches_project_rotation_convention():
    a, b, c = 0.3, -0.7, 1.1
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    np.testing.assert_allclose(pm._rpy_matrix(a, b, c), rz @ ry @ rx, atol=1e-12)


def test_toy_object_is_indexed_and_scaled(tmp_path):
    write_toy_object(tmp_path, size=2.0)
    index = pm.index_dataset(tmp_path)
    (inst,) = index.instances
    assert (inst.task, inst.joint, inst.link, inst.joint_kind, inst.semantic) == (
        "OpenCabinetDoor", "joint_0", "link_0", "revolute", "rotation_door")
    assert inst.scale == pytest.approx(category_size("StorageFurniture") / 2.1)
    assert inst.urdf == (tmp_path / "toy" / "mobility.urdf").resolve()
    assert pm.index_dataset(tmp_path, normalize_scale=False).instances[0].scale == 1.0


def test_missing_directory_names_the_fix(tmp_path):
    with pytest.raises(pm.DatasetError, match="does not exist.*dataset_dir.*PARTNET_MOBILITY_DIR"):
        pm.index_dataset(tmp_path / "nowhere")


def test_empty_directory_names_the_fix(tmp_path):
    (tmp_path / "not_an_object").mkdir()
    with pytest.raises(pm.DatasetError, match="holds no PartNet-Mobility object"):
        pm.index_dataset(tmp_path)


def test_missing_mesh_is_reported_per_object(tmp_path):
    write_toy_object(tmp_path, "broken", missing_mesh=True)
    write_toy_object(tmp_path, "good")
    index = pm.index_dataset(tmp_path)
    assert [i.object_id for i in index.instances] == ["good"]
    (problem,) = [p for p in index.problems if p.skipped]
    assert problem.object_id == "broken"
    assert "missing mesh" in problem.reason and "absent.obj" in problem.reason and "re-download" in problem.reason
    with pytest.raises(pm.ObjectError, match="missing mesh"):
        pm.index_object(tmp_path / "broken")


def test_object_with_only_fixed_joints_is_reported(tmp_path):
    write_toy_object(tmp_path, "frozen", joint_type="fixed")
    write_toy_object(tmp_path, "good")
    index = pm.index_dataset(tmp_path)
    assert [i.object_id for i in index.instances] == ["good"]
    (problem,) = [p for p in index.problems if p.skipped]
    assert problem.object_id == "frozen" and "no movable joint" in problem.reason


def test_missing_semantics_assigns_by_joint_kind(tmp_path):
    write_toy_object(tmp_path, "drawer", category="Table", joint_type="prismatic", semantics_file=False)
    index = pm.index_dataset(tmp_path)
    (inst,) = index.instances
    assert inst.semantic is None and inst.task == "OpenTableDrawer"
    (note,) = index.problems
    assert not note.skipped and "semantics.txt" in note.reason


def test_continuous_joint_and_unknown_category(tmp_path):
    write_toy_object(tmp_path, "laptop", category="Laptop", joint_type="continuous", semantic="screen")
    (inst,) = pm.index_dataset(tmp_path).instances
    assert inst.task == "OpenAnyPart" and inst.joint_kind == "revolute"
    assert (inst.lower, inst.upper) == pm.CONTINUOUS_RANGE
    assert inst.scale == pytest.approx(category_size("Laptop") / 2.1)


def test_unlimited_revolute_joint_is_skipped_with_a_reason(tmp_path):
    write_toy_object(tmp_path, "bad_limits", limits=(1.0, 1.0))
    index = pm.index_dataset(tmp_path)
    assert not index.instances
    reasons = [p.reason for p in index.problems]
    assert any("no usable <limit>" in r for r in reasons) and any("no movable joint" in r for r in reasons)


def test_dataset_dir_from_environment(tmp_path, monkeypatch):
    write_toy_object(tmp_path / "pm", "toy")
    monkeypatch.setenv(pm.ENV_VAR, str(tmp_path / "pm"))
    assert pm.resolve_dataset_dir() == (tmp_path / "pm").resolve()
    monkeypatch.delenv(pm.ENV_VAR)
    monkeypatch.setenv("MS_ASSET_DIR", str(tmp_path / "ms"))
    assert pm.default_dataset_dir() == tmp_path / "ms" / "partnet_mobility" / "dataset"
    with pytest.raises(pm.DatasetError, match="ManiSkill's default folder"):
        pm.resolve_dataset_dir()


def test_real_splits_are_disjoint_stable_halves():
    ids = [str(i) for i in range(1000, 1400)]
    train = {i for i in ids if pm.in_split(i, "train")}
    val = {i for i in ids if pm.in_split(i, "val")}
    assert not train & val and train | val == set(ids) == {i for i in ids if pm.in_split(i, "test")}
    assert 150 < len(train) < 250  # about half
    assert pm.split_of("40147") == pm.split_of("40147")
    with pytest.raises(ValueError, match="valid splits"):
        pm.in_split("40147", "dev")


def test_cli_lists_tasks_counts_and_problems(tmp_path, capsys):
    from aot_envs.assets.__main__ import main

    write_toy_object(tmp_path, "good")
    write_toy_object(tmp_path, "broken", missing_mesh=True)
    assert main(["list", "--dataset-dir", str(tmp_path), "--json", str(tmp_path / "index.json")]) == 0
    out = capsys.readouterr().out
    assert "OpenCabinetDoor" in out and "StorageFurniture" in out
    assert "Skipped objects (1):" in out and "broken: URDF references 1 missing mesh" in out
    saved = json.loads((tmp_path / "index.json").read_text())
    assert [i["object_id"] for i in saved["instances"]] == ["good"]
    assert main(["list", "--dataset-dir", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_procedural_objects_come_at_real_size():
    try:
        from aot_envs.assets.procedural import generate_split
    except ImportError as e:
        pytest.skip(f"the procedural generator is not available yet ({e})")
    instances = list_instances(source="procedural", split="test")
    assert instances and all(i.scale == 1.0 for i in instances)  # indexed as they are
    # Their own size, measured by our forward kinematics, is their category's (no unit slip).
    normalized = pm.index_dataset(generate_split("test"), normalize_scale=True)
    implied = np.array([i.scale for i in normalized.instances])
    assert 0.5 < implied.min() and implied.max() < 2.0
    assert not [p for p in normalized.problems if p.skipped]


def test_unreadable_mesh_is_reported_not_raised(tmp_path):
    obj = write_toy_object(tmp_path, "ragged")
    (obj / "textured_objs" / "door.obj").write_text("v 1 2\nv 1 2 3\n")  # a vertex with 2 coordinates
    write_toy_object(tmp_path, "good")
    index = pm.index_dataset(tmp_path)
    assert [i.object_id for i in index.instances] == ["good"]
    (problem,) = [p for p in index.problems if p.skipped]
    assert problem.object_id == "ragged" and "could not be read" in problem.reason


def test_available_sources_drop_a_missing_partnet_folder_and_say_so(tmp_path, capsys):
    from aot_envs.assets.sources import available_sources

    assert available_sources(("procedural", "partnet"), tmp_path) == ["procedural", "partnet"]
    missing = tmp_path / "absent"
    assert available_sources(("procedural", "partnet"), missing) == ["procedural"]
    assert "skipping partnet" in capsys.readouterr().out
