"""Load procedural objects in SAPIEN and drive every movable joint through its range.

    python scripts/check_procedural_physics.py [--split test] [--n-per-category 3] [--pull-newton 30]

For each object: load with `load_multiple_collisions_from_file=True` (as ManiSkill loads
PartNet-Mobility) and set each joint's friction from the URDF (SAPIEN's loader ignores it), then for each movable joint (one at a time) (1) apply a pure external force of
`--pull-newton` at the moving link's handle (or its centre of mass) along the opening direction for
1 s and report how far it opened, and (2) PD-drive it to its upper limit for 2 s and check it gets
there (> 85%) with no NaN and no explosion. Prints one line per joint and a JSON summary.
"""

from __future__ import annotations

import json
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sapien
import tyro

from aot_envs.assets.procedural import generate_split


@dataclass
class Args:
    split: str = "test"
    """Procedural split to check."""
    n_per_category: int = 3
    """Objects per category (the first seeds of the split)."""
    pull_newton: float = 30.0
    """Force of the simulated gripper pull, N."""
    out_dir: Path | None = None
    """Where to generate the split (default: a fresh temporary folder)."""


def joint_world_axis(joint) -> tuple[np.ndarray, np.ndarray]:
    pose = joint.get_global_pose()
    mat = pose.to_transformation_matrix()
    return mat[:3, 3], mat[:3, 0]  # PhysX joints move along / about their frame's x axis


def check_object(urdf: Path, pull: float) -> list[dict]:
    results = []
    movable_names = None
    frictions = {j.get("name"): float(j.find("dynamics").get("friction"))
                 for j in ET.parse(urdf).getroot().findall("joint") if j.find("dynamics") is not None}
    for target_index in range(64):
        scene = sapien.Scene()
        scene.set_timestep(1 / 240)
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.load_multiple_collisions_from_file = True
        art = loader.load(str(urdf))
        joints = art.get_active_joints()
        # SAPIEN 3.0.3's URDF loader applies <dynamics damping> (as drive damping) but drops
        # <dynamics friction>, leaving PhysX's default 0.05: apply the file's value ourselves.
        for j in joints:
            j.set_friction(frictions[j.name])
        if movable_names is None:
            movable_names = [j.name for j in joints]
        if target_index >= len(joints):
            break
        joint = joints[target_index]
        lower, upper = joint.get_limits()[0]
        link = joint.child_link
        mass = link.mass
        # (1) a pull at the link's centre of mass, tangent to its motion.
        origin, axis = joint_world_axis(joint)
        com = link.get_entity_pose().to_transformation_matrix()[:3, :3] @ link.cmass_local_pose.p + link.get_entity_pose().p
        if joint.type == "prismatic":
            direction = axis
        else:
            direction = np.cross(axis, com - origin)
            direction /= max(np.linalg.norm(direction), 1e-9)
        lever = float(np.linalg.norm(np.cross(axis, com - origin)))
        for _ in range(240):
            if joint.type != "prismatic" and lever < 0.03:
                # A knob turns about its own centre: twist it as fingers would, 30 N at 3 cm.
                link.add_force_torque(np.zeros(3), pull * 0.03 * axis)
            else:
                link.add_force_at_point(pull * direction, com)
            scene.step()
            origin, axis = joint_world_axis(joint)
            com = link.get_entity_pose().to_transformation_matrix()[:3, :3] @ link.cmass_local_pose.p + link.get_entity_pose().p
            if joint.type != "prismatic":
                direction = np.cross(axis, com - origin)
                direction /= max(np.linalg.norm(direction), 1e-9)
        pulled = float((art.get_qpos()[target_index] - lower) / (upper - lower))
        # (1b) a light touch: 2 N for 0.1 s from closed, then 1 s free.
        art.set_qpos(np.array([lim[0] for lim in art.get_qlimits()]))
        art.set_qvel(np.zeros(art.dof))
        for step in range(264):
            if step < 24:
                link.add_force_at_point(2.0 * direction, com)
            scene.step()
        touched = float((art.get_qpos()[target_index] - lower) / (upper - lower))
        # (2) PD drive from closed to the upper limit for 2 s.
        art.set_qpos(np.array([lim[0] for lim in art.get_qlimits()]))
        art.set_qvel(np.zeros(art.dof))
        # A soft drive (gravity makes a lifted lid sag a little below its target).
        joint.set_drive_properties(stiffness=1e3 * max(mass, 0.1), damping=1e2 * max(mass, 0.1))
        joint.set_drive_target(upper)
        max_speed = 0.0
        for _ in range(480):
            scene.step()
            max_speed = max(max_speed, float(np.abs(art.get_qvel()).max()))
        q = art.get_qpos()
        reached = float((q[target_index] - lower) / (upper - lower))
        ok = bool(np.all(np.isfinite(q)) and reached > 0.85 and max_speed < 50)
        results.append(dict(object=urdf.parent.name, joint=joint.name, type=joint.type, mass=round(mass, 3),
                            range=[round(float(lower), 3), round(float(upper), 3)],
                            pulled=round(pulled, 3), touched=round(touched, 3), reached=round(reached, 3), max_speed=round(max_speed, 2), ok=ok))
    return results


def main(args: Args) -> int:
    import tempfile
    out = args.out_dir or Path(tempfile.mkdtemp(prefix="aot_proc_check_"))
    folder = generate_split(args.split, out_dir=out, n_per_category=args.n_per_category)
    all_results = []
    for urdf in sorted(folder.glob("*/mobility.urdf")):
        for r in check_object(urdf, args.pull_newton):
            all_results.append(r)
            print(("OK  " if r["ok"] else "BAD ") + json.dumps(r))
    bad = [r for r in all_results if not r["ok"]]
    summary = dict(joints=len(all_results), ok=len(all_results) - len(bad),
                   opened_by_pull=sum(r["pulled"] > 0.05 for r in all_results),
                   median_pulled=float(np.median([r["pulled"] for r in all_results])),
                   median_touched=float(np.median([r["touched"] for r in all_results])),
                   max_touched=max(r["touched"] for r in all_results))
    print(json.dumps(summary))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
