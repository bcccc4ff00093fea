"""The oracle over every instance: procedural test set (per task) and the dev objects.

    python bench/oracle_solvability.py [--sources procedural partnet] [--seeds 1] [--limit-per-task 0] [--workers 2]

With 2 workers (the default) the 534 episodes take about 7-9 minutes on 2 cores (about 22
in one process, measured beside another run).

Targets (issue 4): >= 95% of the procedural test instances of each of the 17 tasks, >= 80% of the
dev instances. Writes results/oracle_solvability.json.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from collections import defaultdict
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path

import tyro
from tqdm import tqdm

from aot_envs import make_any_part_env
from aot_envs.tasks import ALL_TASKS
from agents.oracle import run_episode
from agents.provenance import run_record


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
    tasks: tuple[str, ...] = ()
    """Run only these tasks (e.g. `--tasks ToggleSwitch TurnFaucet`; default: all). A partial run does
    not judge the per-task target: write it somewhere other than the default `--out`."""
    workers: int = 2
    """Processes running episodes in parallel (each episode resets its instance with its seed, so the
    results do not depend on this)."""
    out: Path = Path("results/oracle_solvability.json")


_ENVS: dict = {}
"""A worker's envs, one per (source, dataset_dir), made on first use."""


def _episode(job: tuple) -> dict:
    """One oracle episode: job = (source, dataset_dir, task, object_id, joint, key, seed)."""
    source, dataset_dir, task, object_id, joint, key, seed = job
    if (source, dataset_dir) not in _ENVS:
        _ENVS[source, dataset_dir] = make_any_part_env(source, dataset_dir)
    t0 = time.perf_counter()
    try:
        r = run_episode(_ENVS[source, dataset_dir], seed=seed, options={"object_id": object_id, "joint": joint})
        r = {k: r[k] for k in ("success", "open_fraction", "steps", "grasp_kind", "regrasps")}
    except Exception as e:  # a crash is a failure of that instance, recorded
        r = dict(success=False, error=f"{type(e).__name__}: {e}")
    r.update(key=key, task=task, seed=seed, seconds=round(time.perf_counter() - t0, 2))
    return r


def run_source(source: str, args: Args) -> dict:
    env = make_any_part_env(source, args.dataset_dir)
    instances = env.unwrapped.sim_env.instances
    if args.workers > 1:
        env.close()  # the workers make their own
    else:
        _ENVS[source, args.dataset_dir] = env  # the episodes run in this process, in this env
    per_task = defaultdict(list)
    for inst in instances:
        if not args.tasks or inst.task in args.tasks:
            per_task[inst.task].append(inst)
    jobs = [(source, args.dataset_dir, task, inst.object_id, inst.joint, inst.key, seed)
            for task, insts in sorted(per_task.items()) for inst in insts[: args.limit_per_task or None]
            for seed in range(args.seeds)]
    episodes = []
    # Spawned, not forked: SAPIEN and torch do not survive a fork safely.
    with mp.get_context("spawn").Pool(args.workers) if args.workers > 1 else nullcontext() as pool:
        results = pool.imap(_episode, jobs) if pool else map(_episode, jobs)
        for r in tqdm(results, total=len(jobs), desc=f"oracle on {source}", unit="ep"):
            episodes.append(r)
            tqdm.write(f"{source} {r}")
    for worker_env in _ENVS.values():
        worker_env.close()
    _ENVS.clear()
    tasks = {}
    for task in sorted(per_task):
        eps = [e for e in episodes if e["task"] == task]
        tasks[task] = dict(episodes=len(eps), successes=sum(e["success"] for e in eps),
                           rate=sum(e["success"] for e in eps) / max(len(eps), 1))
    total = sum(e["success"] for e in episodes)
    return dict(tasks=tasks, episodes=episodes, overall_rate=total / max(len(episodes), 1),
                n_episodes=len(episodes))


def main(args: Args) -> dict:
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    unknown = sorted(set(args.tasks) - {t.name for t in ALL_TASKS})
    if unknown:
        raise ValueError(f"unknown --tasks {unknown}; valid: {sorted(t.name for t in ALL_TASKS)}")
    t0 = time.perf_counter()
    config = {k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()}
    result = dict(config=config, meta={})  # meta is filled in at the end (its wall time); listed first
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
    result["meta"] = run_record(time.perf_counter() - t0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
