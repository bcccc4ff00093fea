"""Does a target part stay where it starts when nothing touches it? (procedural test set, dev objects)

    python bench/untouched_drift.py [--sources procedural partnet] [--steps 60] [--threshold 0.02]

Issue 4 asks that the target joint start at 0% and that the part stay where it is left (the target
joint's friction and damping, `aot_envs.assets.loading.PhysicsConfig`, and the static hold of a part
that gravity would open, `aot_envs.assets.joint_hold`). Every instance is reset
and stepped `steps` times with the gripper holding still where it starts (away from the object);
the largest open fraction reached is recorded, with the effort of the target joint's static hold
(0 where gravity does not open the part). A part that opens by itself more than `threshold`
(a bucket handle that starts upright and falls, a window that tilts open) is a defect of the
env's physics or of the asset: a policy grasping the initial placement closes on air, and an
opening the agent did not cause is excluded from success only by the contact window.
Writes results/bench/untouched_drift.json.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import tyro
from tqdm import tqdm

from agents.provenance import run_record
from aot_envs import make_any_part_env
from aot_envs.assets.sources import available_sources

STILL = np.array([0, 0, 0, 0, 0, 0, 1], np.float32)
"""No motion, gripper open."""


@dataclass
class Args:
    sources: tuple[str, ...] = ("procedural", "partnet")
    """Which sets to run (`partnet` = the dev objects unless --dataset-dir says otherwise)."""
    dataset_dir: str | None = None
    """PartNet-Mobility folder for `partnet` (default: ../shared/partnet_mobility_dev)."""
    steps: int = 60
    """Untouched control steps per instance (20 per second)."""
    threshold: float = 0.02
    """Open fraction above which an instance counts as drifting."""
    out: Path = Path("results/bench/untouched_drift.json")


def run_source(source: str, args: Args) -> dict:
    env = make_any_part_env(source, args.dataset_dir)
    rows = []
    for inst in tqdm(env.unwrapped.sim_env.instances, desc=source, unit="instance"):
        _, info = env.reset(seed=0, options={"object_id": inst.object_id, "joint": inst.joint})
        reached = info["open_fraction"]
        for _ in range(args.steps):
            _, _, _, _, info = env.step(STILL)
            reached = max(reached, info["open_fraction"])
        rows.append(dict(key=inst.key, task=inst.task, category=inst.category, max_open_fraction=round(float(reached), 4),
                         hold_effort=round(env.unwrapped.sim_env.hold_effort, 4)))
    env.close()
    drifting = [r for r in rows if r["max_open_fraction"] > args.threshold]
    held = sum(r["hold_effort"] > 0 for r in rows)
    return dict(instances=len(rows), drifting=len(drifting), held=held, drifting_instances=drifting, all=rows)


def main(args: Args) -> None:
    t0 = time.perf_counter()
    out = dict(config={**asdict(args), "out": str(args.out)})
    for source in available_sources(args.sources, args.dataset_dir):
        out[source] = run_source(source, args)
        print(f"{source}: {out[source]['drifting']} of {out[source]['instances']} instances open more than "
              f"{args.threshold:.0%} in {args.steps} untouched steps; {out[source]['held']} have a static hold")
        for r in out[source]["drifting_instances"]:
            print(f"  {r['key']:40s} {r['category']:16s} {r['max_open_fraction']:.3f}")
    out["meta"] = run_record(time.perf_counter() - t0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
