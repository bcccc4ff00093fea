"""The oracle over every instance: procedural test set (per task) and the dev objects.

    python bench/oracle_solvability.py [--sources procedural partnet] [--seeds 1] [--limit-per-task 0] [--workers 2]
    python bench/oracle_solvability.py --plot-only    # re-draw results/oracle_solvability.png from the JSON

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
    """The JSON; its plot goes beside it (`.png`)."""
    plot_only: bool = False
    """Only re-draw the plot from an existing `--out` JSON (no episodes run)."""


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


def render_plot(result: dict, out: Path) -> None:
    """Per-task success of each source in `result` (this script's JSON) as bars, with the targets
    (95% per procedural task, 80% of the dev objects overall): `out` (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sources = [src for src in ("procedural", "partnet") if "tasks" in result.get(src, {})]
    tasks = sorted({t for src in sources for t in result[src]["tasks"]})
    x, width = np.arange(len(tasks)), 0.8 / max(1, len(sources))
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(tasks) + 2), 4.5))
    for k, src in enumerate(sources):
        per_task = result[src]["tasks"]
        rates = [100 * per_task[t]["rate"] if t in per_task else np.nan for t in tasks]
        bars = ax.bar(x + k * width - 0.4 + width / 2, rates, width,
                      label=f"{src}: {100 * result[src]['overall_rate']:.1f}% of {result[src]['n_episodes']}")
        for bar, t in zip(bars, tasks):
            if t in per_task:
                ax.annotate(f"{per_task[t]['successes']}/{per_task[t]['episodes']}", (bar.get_x() + bar.get_width() / 2, 1),
                            ha="center", va="bottom", rotation=90, fontsize=6, color="white")
    ax.axhline(95, color="black", lw=0.7, ls="--", label="target: 95% per procedural task")
    ax.axhline(80, color="grey", lw=0.7, ls=":", label="target: 80% of the dev objects")
    ax.set_xticks(x, tasks, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("oracle success %")
    ax.set_ylim(0, 120)  # room for the legend above the bars
    ax.set_yticks(range(0, 101, 20))
    ax.legend(fontsize=7, loc="upper center", ncols=4)
    meta = result.get("meta", {})
    ax.set_title(f"Oracle solvability per task (git {str(meta.get('git_commit', '?'))[:7]}, {meta.get('date', '?')[:10]})", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(args: Args) -> dict:
    if args.plot_only:
        if not args.out.exists():
            raise FileNotFoundError(f"--plot-only needs an existing {args.out}; run without it first")
        result = json.loads(args.out.read_text())
        render_plot(result, args.out.with_suffix(".png"))
        print(f"wrote {args.out.with_suffix('.png')}")
        return result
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
    render_plot(result, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and its plot beside it")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
