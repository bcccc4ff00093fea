"""The one evaluation loop: success rates of every policy on the same instances and seeds.

    python evaluate.py --table                                   # the default table (make table)
    python evaluate.py --policies oracle,aotnet --tasks OpenDoor,OpenCabinetDrawer --episodes 2
    python evaluate.py --table --asset-source partnet --dataset-dir DIR

Writes the JSON first (`--out`), then renders the table and plot beside it from that JSON:
`table.md` and `success_by_task.png` for `eval.json` (the default with `--table`, which also
updates the README's table and results/README.md), `<name>_table.md` and
`<name>_success_by_task.png` for any other `<name>.json`.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import tyro

from agents import evaluation as ev
from agents import report
from agents.provenance import run_record

ROOT = Path(__file__).resolve().parent


@dataclass
class EvalConfig:
    table: bool = False
    """Build the full default table: every policy (untrained RL rows are marked, not run), every
    task, written to results/eval.json, results/table.md, results/success_by_task.png and the README."""
    policies: str = "oracle,aotnet"
    """Comma-separated policies, or `all`: oracle, aotnet, sac/raw, sac/raw_jp, sac/aot, tqc/raw, tqc/raw_jp,
    tqc/aot, sb3-sac/raw_jp."""
    tasks: str = "all"
    """Comma-separated task names (e.g. OpenDoor,OpenCabinetDrawer), or `all` for the 17 tasks."""
    episodes: int = 5
    """Episodes per task (distinct instances in key order, cycling if a task has fewer)."""
    split: str = "test"
    """Asset split to evaluate on."""
    asset_source: Literal["procedural", "partnet"] = "procedural"
    """Procedural objects (default, no download) or the real PartNet-Mobility dataset."""
    dataset_dir: Path | None = None
    """PartNet-Mobility folder (else $PARTNET_MOBILITY_DIR or ManiSkill's asset folder)."""
    out: Path | None = None
    """Results JSON; default results/eval.json with --table, else runs/eval/<time>.json."""
    workers: int = 2
    """Worker processes running episodes in parallel."""
    record: Path | None = None
    """Folder for one mp4 per episode from a ManiSkill render camera."""
    seed: int = 0
    """Base seed: task episode k uses seed + k, for every policy alike."""
    num_points: int | None = None
    """Points per goal cloud (default: the env's 2048, which the table and the RL policies use). A
    denser cloud shows small handles the default misses: see results/ablations/README.md, `n8192_*`."""
    merge_into: Path | None = None
    """An earlier result JSON (e.g. results/eval.json): replace its rows of `--policies` by this run's
    (same tasks, episodes, split and seed, checked) and re-render it, instead of writing a new file.
    For re-measuring one policy without rerunning the whole table."""


def main(cfg: EvalConfig) -> dict:
    from aot_envs.assets import list_instances

    if cfg.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {cfg.episodes}")
    if cfg.num_points is not None and cfg.num_points < 1:
        raise SystemExit(f"--num-points must be >= 1, got {cfg.num_points}")
    if cfg.table and cfg.num_points is not None and cfg.out is None:
        raise SystemExit("--table with --num-points would overwrite the default table (the env's default "
                         "resolution): give --out")
    if cfg.workers < 1:
        raise SystemExit(f"--workers must be >= 1, got {cfg.workers}")
    try:
        policies = ev.resolve_policies("all" if cfg.table else cfg.policies)
        tasks = ev.resolve_tasks(cfg.tasks)
    except ValueError as e:
        raise SystemExit(str(e)) from None

    not_available = {p.name: p.unavailable_reason() for p in policies if not p.available()}
    if not cfg.table and not_available:
        raise SystemExit("\n".join(
            f"policy {p.name}: {p.missing_requirement()}" if p.missing_requirement() is not None
            else f"policy {p.name}: checkpoint {p.checkpoint} is missing; train it with `{p.train_command}`"
            for p in policies if p.name in not_available))
    runnable = [p for p in policies if p.available()]

    dataset_dir = str(cfg.dataset_dir) if cfg.dataset_dir else None
    try:
        instances = list_instances(cfg.asset_source, split=cfg.split, dataset_dir=dataset_dir)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    by_task: dict[str, list] = {}
    for inst in instances:
        by_task.setdefault(inst.task, []).append(inst)
    if cfg.asset_source == "partnet" and cfg.tasks == "all" and by_task.get(ev.OPEN_ANY_PART.name):
        tasks = tasks + [ev.OPEN_ANY_PART.name]  # novel categories
    missing_tasks = [t for t in tasks if not by_task.get(t)]
    if missing_tasks:
        print(f"note: no instances in split {cfg.split!r} for {', '.join(missing_tasks)}", file=sys.stderr)

    jobs = ev.plan_jobs(runnable, tasks, by_task, cfg.episodes, cfg.seed)
    if not jobs:
        raise SystemExit("nothing to evaluate: no instances for the chosen tasks and split")
    settings = ev.EnvSettings(cfg.asset_source, dataset_dir, cfg.split, str(cfg.record) if cfg.record else None,
                              cfg.num_points)

    t0 = time.perf_counter()
    rows = ev.run_jobs(jobs, settings, workers=cfg.workers)
    wall = time.perf_counter() - t0

    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()}
    result = {
        "config": config,
        "meta": run_record(wall),
        "not_available": not_available,
        "training": {p.name: b for p in runnable if (b := p.training_budget()) is not None},
        "episodes": rows,
        "summary": ev.summarize(rows),
    }
    if cfg.merge_into is not None:
        result, out = _merge(result, Path(cfg.merge_into)), Path(cfg.merge_into)
    else:
        out = cfg.out or (ROOT / "results" / "eval.json" if cfg.table
                          else ROOT / "runs" / "eval" / time.strftime("%Y%m%d-%H%M%S.json"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    table = cfg.table or (cfg.merge_into is not None and result["config"].get("table"))
    report.render_all(out, readme=ROOT / "README.md" if table else None)
    print(report.summary_table(result))
    print(f"\nwrote {out} and its table and plot beside it in {wall:.0f} s")
    return result


def _merge(new: dict, path: Path) -> dict:
    """`path`'s result with the rows of `new`'s policies replaced by `new`'s; the merge is logged in
    `meta.merges`."""
    old = json.loads(path.read_text())
    for key in ("split", "asset_source", "episodes", "seed", "dataset_dir", "num_points"):
        if old["config"].get(key) != new["config"].get(key):
            raise SystemExit(f"--merge-into {path}: its {key} is {old['config'].get(key)!r}, this run's "
                             f"{new['config'].get(key)!r}; rerun with the same flags")
    policies = {r["policy"] for r in new["episodes"]}
    rows = [r for r in old["episodes"] if r["policy"] not in policies] + new["episodes"]
    old["episodes"] = rows
    old["summary"] = ev.summarize(rows)
    old["training"] = {**old.get("training", {}), **new["training"]}
    old["not_available"] = {k: v for k, v in old.get("not_available", {}).items() if k not in policies}
    old["meta"].setdefault("merges", []).append(new["meta"] | {"policies": sorted(policies)})
    return old


if __name__ == "__main__":
    main(tyro.cli(EvalConfig))
