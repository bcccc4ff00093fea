"""The procedural generator: PartNet-Mobility layout, determinism, task coverage, sizes, handles.

The SAPIEN load-and-drive check of every object lives in `tests/test_assets_loading.py`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from aot_envs.assets.procedural import (DEFAULT_N_PER_CATEGORY, GENERATORS, TEST_SEED0, generate_object,
                                        generate_split, split_seeds)
from aot_envs.assets.procedural import mesh
from aot_envs.tasks import CATEGORIES, CATEGORY_SIZE_M, TASKS, task_for

PARTNET_MOTION_WORDS = {"hinge", "slider", "static", "free", "heavy"}


@pytest.fixture(scope="module")
def test_split(tmp_path_factory) -> Path:
    """The default test split, generated once for the module."""
    return generate_split("test", out_dir=tmp_path_factory.mktemp("proc"))


def _objects(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir())


def _parse(obj_dir: Path):
    """(category, semantics {link: (motion, label)}, URDF root, link world origins {link: (3,)})."""
    meta = json.loads((obj_dir / "meta.json").read_text())
    sem = {}
    for line in (obj_dir / "semantics.txt").read_text().splitlines():
        link, motion, label = line.split()
        sem[link] = (motion, label)
    root = ET.parse(obj_dir / "mobility.urdf").getroot()
    parent = {j.find("child").get("link"): (j.find("parent").get("link"), np.array(j.find("origin").get("xyz").split(), float))
              for j in root.findall("joint")}

    def origin(link: str) -> np.ndarray:
        return np.zeros(3) if link not in parent else parent[link][1] + origin(parent[link][0])

    origins = {l.get("name"): origin(l.get("name")) for l in root.findall("link")}
    return meta["model_cat"], sem, root, origins


def _obj_blocks(path: Path) -> dict[str, np.ndarray]:
    """Vertices `(N, 3)` of each `o` block of an OBJ file."""
    blocks, name = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("o "):
            name = line[2:]
            blocks[name] = []
        elif line.startswith("v "):
            blocks[name].append([float(x) for x in line.split()[1:4]])
    return {k: np.asarray(v) for k, v in blocks.items()}


def test_same_seed_gives_byte_identical_files(tmp_path):
    for category in ("StorageFurniture", "Bucket", "Switch"):
        a = generate_object(category, 7, tmp_path / "a")
        b = generate_object(category, 7, tmp_path / "b")
        files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
        files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
        assert files_a == files_b
        for rel in files_a:
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
        c = generate_object(category, 8, tmp_path / "c")
        assert (c / "mobility.urdf").read_text().replace(c.name, "") != (a / "mobility.urdf").read_text().replace(a.name, "")


def test_train_and_test_seeds_do_not_overlap():
    train, test = split_seeds("train", DEFAULT_N_PER_CATEGORY["train"]), split_seeds("test", 10_000)
    assert not set(train) & set(test)
    assert test[0] == TEST_SEED0
    with pytest.raises(ValueError, match="valid splits"):
        split_seeds("val", 3)


def test_layout_meta_and_semantics(test_split):
    objects = _objects(test_split)
    assert Counter(json.loads((o / "meta.json").read_text())["model_cat"] for o in objects) == \
        {c: DEFAULT_N_PER_CATEGORY["test"] for c in CATEGORIES}
    for obj in objects:
        assert obj.name.startswith("proc_")
        category, sem, root, _ = _parse(obj)
        links = {l.get("name") for l in root.findall("link")}
        assert "base" in links and set(sem) == links - {"base"}, obj.name
        assert all(motion in PARTNET_MOTION_WORDS for motion, _ in sem.values())
        for joint in root.findall("joint"):
            kind, child = joint.get("type"), joint.find("child").get("link")
            motion = sem[child][0]
            assert (kind, motion) in {("revolute", "hinge"), ("prismatic", "slider"), ("fixed", "static"),
                                      ("fixed", "free"), ("fixed", "heavy")}, (obj.name, kind, motion)
            if kind != "fixed":
                lo, hi = float(joint.find("limit").get("lower")), float(joint.find("limit").get("upper"))
                assert lo == 0.0 and hi > lo
                dyn = joint.find("dynamics")
                assert float(dyn.get("damping")) > 0 and float(dyn.get("friction")) >= 0
        for link in root.findall("link"):
            if link.get("name") == "base":
                continue
            mass = float(link.find("inertial/mass").get("value"))
            inertia = link.find("inertial/inertia")
            tensor = np.array([[float(inertia.get("i" + "".join(sorted(r + c)))) for c in "xyz"] for r in "xyz"])
            assert mass > 0 and np.linalg.eigvalsh(tensor).min() > 0, (obj.name, link.get("name"))
            for geom in link.findall("collision/geometry/mesh"):
                assert (obj / geom.get("filename")).is_file()
                assert not Path(geom.get("filename")).is_absolute()


def _joint_ranges(test_split):
    """(category, kind, semantic, upper) of every movable joint of the split."""
    out = []
    for obj in _objects(test_split):
        category, sem, root, _ = _parse(obj)
        for joint in root.findall("joint"):
            if joint.get("type") in ("revolute", "prismatic"):
                out.append((category, joint.get("type"), sem[joint.find("child").get("link")][1],
                            float(joint.find("limit").get("upper")), obj.name))
    return out


def test_every_task_gets_at_least_20_test_instances(test_split):
    counts = Counter()
    for category, kind, semantic, _, _ in _joint_ranges(test_split):
        task = task_for(category, kind, semantic)
        if task is not None:
            counts[task.name] += 1
    assert {t.name: counts[t.name] for t in TASKS if counts[t.name] < 20} == {}
    # Tasks that accept both joint kinds get both.
    kinds = {(c, k) for c, k, s, _, _ in _joint_ranges(test_split) if task_for(c, k, s)}
    for category in ("Kettle", "Switch", "Window"):
        assert {(category, "revolute"), (category, "prismatic")} <= kinds, category


def test_joint_limits_are_realistic(test_split):
    deg = np.degrees
    for category, kind, semantic, upper, name in _joint_ranges(test_split):
        task = task_for(category, kind, semantic)
        if task is None:
            continue
        if "Door" in task.name and kind == "revolute":
            assert 85 <= deg(upper) <= 125, (name, deg(upper))
        elif task.name in ("OpenBoxLid", "OpenTrashCanLid"):
            assert 85 <= deg(upper) <= 115, (name, deg(upper))
        elif task.name == "ToggleSwitch" and kind == "revolute":
            assert 15 <= deg(upper) <= 45, (name, deg(upper))
        elif task.name == "TurnFaucet":
            assert 75 <= deg(upper) <= 105, (name, deg(upper))
        elif task.name == "FlipBucketHandle":
            assert 90 <= deg(upper) <= 180.001, (name, deg(upper))
        elif task.name == "OpenCabinetDrawer":
            assert 0.1 <= upper <= 0.6, (name, upper)


def test_sizes_match_the_category(test_split):
    for obj in _objects(test_split):
        category, _, root, origins = _parse(obj)
        verts = []
        for link in root.findall("link"):
            for geom in link.findall("visual/geometry/mesh"):
                for v in _obj_blocks(obj / geom.get("filename")).values():
                    verts.append(v + origins[link.get("name")])
        verts = np.concatenate(verts)
        extent = verts.max(0) - verts.min(0)
        ratio = extent.max() / CATEGORY_SIZE_M[category]
        # The body is drawn within +-22%; handles and lids may stand out a little further.
        assert 0.7 <= ratio <= 1.35, (obj.name, extent)
        assert abs(verts[:, 2].min()) < 1e-3, (obj.name, "must rest on z = 0")


def test_handles_fit_the_gripper_and_are_separate_collision_pieces(test_split):
    n_handles = 0
    for obj in _objects(test_split):
        meta = json.loads((obj / "meta.json").read_text())
        for h in meta["handles"]:
            assert 0.005 <= h["grip_thickness_m"] <= 0.06, (obj.name, h)
            assert h["protrusion_m"] <= 0.07, (obj.name, h)
        _, sem, root, _ = _parse(obj)
        handle_links = {h["link"] for h in meta["handles"]}
        for link in root.findall("link"):
            files = [g.get("filename") for g in link.findall("collision/geometry/mesh")]
            handle_files = [f for f in files if Path(f).stem.endswith("-handle") or "-handle_" in Path(f).stem]
            assert bool(handle_files) == (link.get("name") in handle_links), (obj.name, link.get("name"))
            if handle_files:
                n_handles += 1
                # The handle is in its own OBJ, apart from the panel it is mounted on, so the
                # link's collision has several convex pieces ...
                # (a bucket's handle or a faucet's lever is the whole moving part).
                if sem[link.get("name")][1] not in ("handle", "switch"):
                    assert len(files) > len(handle_files), (obj.name, link.get("name"))
                assert sum(len(_obj_blocks(obj / f)) for f in files) > 1
                for f in handle_files:
                    # ... and no handle piece was merged with its door: each one is handle-sized.
                    for v in _obj_blocks(obj / f).values():
                        assert np.linalg.norm(v.max(0) - v.min(0)) < 0.7, (obj.name, f)
        assert meta["handles"] or meta["model_cat"] == "Switch", obj.name
    assert n_handles > 300


def test_collision_obj_has_one_block_per_convex_piece(test_split):
    obj = next(o for o in _objects(test_split) if "StorageFurniture" in o.name)
    blocks = _obj_blocks(next((obj / "textured_objs").glob("*-frame.obj")))
    assert len(blocks) >= 5  # top, bottom, two sides, back
    sizes = [np.ptp(v, axis=0) for v in blocks.values()]
    assert all(s.min() < 0.05 for s in sizes)  # every board is thin: no hull spans the whole carcass


def test_bevelled_pieces_are_not_boxes():
    piece = mesh.box((0, 0, 0), (0.2, 0.3, 0.4), bevel=0.02)
    verts, faces = mesh.triangulate(piece)
    mass, com, inertia = mesh.mass_properties(verts, faces, 1000.0)
    box_mass = 0.2 * 0.3 * 0.4 * 1000
    assert 0.9 * box_mass < mass < box_mass  # corners cut off
    assert np.allclose(com, 0, atol=1e-9)
    sharp = mesh.triangulate(mesh.box((0, 0, 0), (0.2, 0.3, 0.4)))
    m2, _, i2 = mesh.mass_properties(*sharp, 1000.0)
    assert np.isclose(m2, box_mass)
    assert np.allclose(np.diag(i2), box_mass / 12 * np.array([0.3**2 + 0.4**2, 0.2**2 + 0.4**2, 0.2**2 + 0.3**2]))


def test_generate_split_is_cached_and_atomic(tmp_path):
    first = generate_split("train", out_dir=tmp_path, n_per_category=1)
    stamp = (first / "proc_Box_0" / "mobility.urdf").stat().st_mtime_ns
    again = generate_split("train", out_dir=tmp_path, n_per_category=1)
    assert again == first and (again / "proc_Box_0" / "mobility.urdf").stat().st_mtime_ns == stamp
    assert first.parent.name.startswith("v")  # versioned: a new generator never reuses it
    assert [p.name for p in first.parent.iterdir()] == [first.name]  # no temporary folders left behind
    assert len(_objects(first)) == len(CATEGORIES)


def test_unknown_category_names_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match="valid"):
        generate_object("Laptop", 0, tmp_path)
    assert set(GENERATORS) == set(CATEGORIES)


def test_generator_imports_neither_aot_core_nor_sapien(tmp_path):
    # Statically: no module of the package imports them ...
    import ast

    package = Path(__file__).resolve().parents[1] / "aot_envs" / "assets" / "procedural"
    for source in package.glob("*.py"):
        for node in ast.walk(ast.parse(source.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not [n for n in names if n.split(".")[0] in ("aot_core", "sapien", "mani_skill")], source
    # ... and at run time, generating an object loads no aot_core.
    code = (
        "import sys; from pathlib import Path; "
        "from aot_envs.assets.procedural import generate_object; "
        f"generate_object('Kettle', 1, Path({str(tmp_path)!r})); "
        "bad = [m for m in sys.modules if m.split('.')[0] == 'aot_core']; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path(__file__).parents[1])
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "proc_Kettle_1" / "mobility.urdf").is_file()


def test_a_drawer_under_doors_is_flush_with_them():
    """A french-door fridge's freezer drawer has its front's face in the doors' plane (give or take a
    shaker front's raised rails, 0.3 of its panel's 1.5-2.5 cm). Recessed under their thicker panels
    (until generator version 3), its edge pull sat 2 mm under the doors' bottom edge and 2 cm behind
    their faces, where no finger fits (`proc_Refrigerator_100018`: the oracle failed)."""
    from aot_envs.assets.procedural.generate import _rng

    checked = 0
    for seed in split_seeds("test", DEFAULT_N_PER_CATEGORY["test"]):
        model = GENERATORS["Refrigerator"](_rng("Refrigerator", seed), seed)
        if model.styles.get("layout") != "french":
            continue
        faces = {name: min(float(piece[..., 0].min()) for link in model.links for part in link.parts
                           if part.name == name for piece in part.pieces) for name in ("drawer", "door")}
        assert faces["door"] - 0.3 * 0.025 - 1e-3 <= faces["drawer"] <= faces["door"] + 1e-3, (seed, faces)
        checked += 1
    assert checked >= 3


def _surface_points(parts, spacing: float = 0.002) -> np.ndarray:
    """(N, 3) points on the parts' pieces: each ring stack's rings, and points at most `spacing` m
    apart on the straight sides between consecutive rings."""
    out = [piece[-1] for part in parts for piece in part.pieces]
    for piece in (piece for part in parts for piece in part.pieces):
        for a, b in zip(piece[:-1], piece[1:]):
            n = int(np.ceil(np.linalg.norm(b - a, axis=1).max() / spacing)) + 1
            t = np.linspace(0, 1, n, endpoint=False)[:, None, None]
            out.append((1 - t) * a + t * b)
    return np.concatenate([p.reshape(-1, 3) for p in out])


def test_a_bucket_bail_swings_clear_over_its_rim():
    """Everywhere along the hinge axis, the bail (wire or grip sleeve) stays at least the fingers'
    room farther from the axis than the body it swings over (wall and rim; the lugs carry the hinge),
    so it passes the rim with room for the fingers that hold it. Drawn through the rim (until
    generator version 4), it passed it only because self-collision is off, and the fingers holding it
    jammed under the rim (`proc_Bucket_100018`: the oracle failed)."""
    from aot_envs.assets.procedural.categories import BAIL_FINGER_ROOM_M
    from aot_envs.assets.procedural.generate import _rng
    from aot_envs.assets.procedural.mesh import orthonormal_frame

    slab = 0.004  # m along the axis
    for seed in split_seeds("test", DEFAULT_N_PER_CATEGORY["test"]):
        model = GENERATORS["Bucket"](_rng("Bucket", seed), seed)
        (joint,) = model.joints
        u, v, _ = orthonormal_frame(joint.axis)  # (u, v, axis) right-handed

        def cylindrical(p):  # (N,) along the axis, (N,) distance from it, (N,) angle about it
            rel = p - joint.origin
            return rel @ joint.axis, np.hypot(rel @ u, rel @ v), np.arctan2(rel @ v, rel @ u)

        h_along, h_radius, h_angle = cylindrical(_surface_points(joint.child.parts))
        b_along, b_radius, b_angle = cylindrical(_surface_points([p for p in model.body.parts if p.name != "lug"]))
        rest = np.median(h_angle[h_radius > 0.05])
        swept = (b_angle - rest) % (2 * np.pi) <= joint.upper  # body the bail passes over as it opens
        inside = swept & (np.abs(b_along) < np.abs(h_along).max() - slab)
        assert inside.sum() > 20, seed
        gaps = [h_radius[np.abs(h_along - y) < slab].min() - r for y, r in zip(b_along[inside], b_radius[inside])]
        assert min(gaps) >= BAIL_FINGER_ROOM_M - 1e-3, (seed, min(gaps))
