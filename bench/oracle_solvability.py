"""The oracle over every instance: procedural test set (per task) and the dev objects.

    python bench/oracle_solvability.py [--sources procedural partnet] [--seeds 1] [--limit-per-task 0]

Targets (issue 4): >= 95% of the procedural test instances of each of the 17 tasks, >= 80% of the
dev instances. Writes results/oracle_solvability.json.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import tyro

from aot_envs import make_any_part_env
from agents.oracle import run_episode


@dataclass
class Args:
    sources: tuple[str, ...] = ("procedural", "partnet")
    """Which sets to run (`partnet` = the dev objects unless --dataset-dir says otherwise)."""
    dataset_dir: str | None = None
    """PartNet-Mobility folder for `partnet` (default: ../shared/partnet_mobility_dev)."""
    seeds: int = 1
    """Episodes per instance (seeds 0..seeds-1)."""
    limit_per_task: int = 0
    """Run at most this many instances per task (0 = all)."""
    out: Path = Path("results/oracle_solvability.json")


def run_source(source: str, args: Args) -> dict:
    env = make_any_part_env(source, args.dataset_dir)
    instances = env.unwrapped.sim_env.instances
    per_task = defaultdict(list)
    for inst in instances:
        per_task[inst.task].append(inst)
    episodes = []
    for task, insts in sorted(per_task.items()):
        for inst in insts[: args.limit_per_task or None]:
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                try:
                    r = run_episode(env, seed=seed, options={"object_id": inst.object_id, "joint": inst.joint})
                    r = {k: r[k] for k in ("success", "open_fraction", "steps", "grasp_kind", "regrasps")}
                except Exception as e:  # a crash is a failure of that instance, recorded
                    r = dict(success=False, error=f"{type(e).__name__}: {e}")
                r.update(key=inst.key, task=task, seed=seed, seconds=round(time.perf_counter() - t0, 2))
                episodes.append(r)
                print(source, r, flush=True)
    env.close()
    tasks = {}
    for task in sorted(per_task):
        eps = [e for e in episodes if e["task"] == task]
        tasks[task] = dict(episodes=len(eps), successes=sum(e["success"] for e in eps),
                           rate=sum(e["success"] for e in eps) / max(len(eps), 1))
    total = sum(e["success"] for e in episodes)
    return dict(tasks=tasks, episodes=episodes, overall_rate=total / max(len(episodes), 1),
                n_episodes=len(episodes))


def main(args: Args) -> dict:
    result = dict(config={k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()})
    for source in args.sources:
        try:
            result[source] = run_source(source, args)
        except Exception as e:
            result[source] = dict(error=f"{type(e).__name__}: {e}")
            print(source, result[source])
    if "procedural" in result and "tasks" in result["procedural"]:
        result["procedural"]["meets_95_per_task"] = all(t["rate"] >= 0.95 for t in result["procedural"]["tasks"].values())
    if "partnet" in result and "overall_rate" in result["partnet"]:
        result["partnet"]["meets_80_overall"] = result["partnet"]["overall_rate"] >= 0.8
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
