"""Whether AOTNet lost an episode by its grasp or by its joint: each failed episode re-run with the truth swapped in.

An AOTNet episode chains a perceived joint (the kinematic AOT) and a grasp grounded on the segmented
camera cloud. For every `aotnet` episode an evaluator JSON lists as failed, this runs the same
instance and seed four ways, each with the controller AOTNet uses:

- `aotnet`: as the evaluator ran it (its maximum opening must match the JSON's: a check that the
  re-run is the same episode);
- `aotnet_grasp+true_joint`: AOTNet's grasp and fallbacks, moved along the ground-truth joint;
- `oracle_grasp+aotnet_joint`: the oracle's grasp (from the part's mesh and labelled handle),
  moved along AOTNet's perceived joint;
- `oracle`: both from the ground truth.

An episode the second variant opens was lost by the joint; one the third opens, by the grasp.

    python scripts/failure_sources.py --results results/eval.json --out results/ablations/sources_table.json
    python scripts/failure_sources.py --results results/eval_dev.json --tasks OpenCabinetDoor

The instances are rebuilt from the JSON's own `config` (asset source, dataset folder, split).
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import tyro
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

VARIANTS = ("aotnet", "aotnet_grasp+true_joint", "oracle_grasp+aotnet_joint", "oracle")


@dataclass
class Config:
    results: Path
    """An evaluator JSON (`python evaluate.py ... --out`) with `aotnet` episodes."""
    out: Path | None = None
    """Where to write the per-episode openings and the summary (default: print only)."""
    tasks: str = "all"
    """Comma-separated task names to keep (as `evaluate.py --tasks` takes them), or `all`."""
    limit: int | None = None
    """At most this many failed episodes (in the JSON's order)."""


class SwappedAgent:
    """AOTNet's controller with its grasp and its joint each taken from AOTNet or the ground truth."""

    privileged = True  # the oracle's half reads the env

    def __init__(self, variant: str):
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; valid: {', '.join(VARIANTS)}")
        self.variant = variant
        self.controller = None

    def reset(self, obs: dict, info: dict, env=None) -> None:
        from agents.aotnet.policy import AOTNetAgent
        from agents.controller import InteractionController
        from agents.oracle import Oracle

        aotnet, oracle = AOTNetAgent(), Oracle()
        aotnet.reset(obs, info)
        oracle.reset(env)
        if self.variant == "aotnet":
            self.controller = aotnet.controller
        elif self.variant == "oracle":
            self.controller = oracle.controller
        elif self.variant == "aotnet_grasp+true_joint":
            c = aotnet.controller
            self.controller = InteractionController(c.grasp.copy(), oracle.kinematics, mode=c.mode, fallbacks=c.fallbacks)
        else:
            g = oracle.grounded
            self.controller = InteractionController(g.grasp.copy(), aotnet.kinematics, mode=g.mode)

    def act(self, obs: dict, info: dict | None = None):
        return self.controller.act(obs)


def source_of(opened: dict[str, bool]) -> str:
    """What lost the episode, from which variants succeeded: `grasp`, `joint`, `either` (swapping either
    in opens it), `both` (only the full truth opens it), `not solvable` (the oracle fails too) or
    `reproduction` (AOTNet's re-run opened it: not the evaluator's episode)."""
    if opened["aotnet"]:
        return "reproduction"
    if not opened["oracle"]:
        return "not solvable"
    joint, grasp = opened["aotnet_grasp+true_joint"], opened["oracle_grasp+aotnet_joint"]
    return "either" if joint and grasp else "joint" if joint else "grasp" if grasp else "both"


def failed_episodes(results: dict, tasks: str) -> list[dict]:
    from agents.evaluation import resolve_tasks

    keep = None if tasks == "all" else set(resolve_tasks(tasks))  # `all`: every task the JSON has, OpenAnyPart too
    return [e for e in results["episodes"] if e["policy"] == "aotnet" and not e["success"]
            and (keep is None or e["task"] in keep)]


def main(cfg: Config) -> dict:
    from agents.evaluation import EnvSettings, Job, make_suite_env, resolve_policies, run_episode
    from agents.provenance import run_record

    if not cfg.results.is_file():
        raise FileNotFoundError(f"no evaluator JSON at {cfg.results}")
    results = json.loads(cfg.results.read_text())
    if "episodes" not in results or "config" not in results:
        raise ValueError(f"{cfg.results} is not an evaluator JSON (no `episodes` and `config`)")
    episodes = failed_episodes(results, cfg.tasks)[:cfg.limit]
    if not episodes:
        raise ValueError(f"{cfg.results} lists no failed aotnet episode (tasks: {cfg.tasks})")
    c = results["config"]
    settings = EnvSettings(asset_source=c["asset_source"], dataset_dir=c["dataset_dir"], split=c["split"],
                           num_points=c.get("num_points"))
    obs_mode = resolve_policies(["aotnet"])[0].obs_mode  # what the evaluator ran it in
    t0, rows = time.perf_counter(), []
    for e in tqdm(episodes, desc="failed episodes", unit="ep"):
        job = Job("aotnet", e["task"], e["category"], e["object_id"], e["joint"], e["seed"])
        env = make_suite_env(e["task"], obs_mode, settings)
        try:
            runs = {v: run_episode(env, SwappedAgent(v), job) for v in VARIANTS}
        finally:
            env.close()
        row = {k: e[k] for k in ("task", "object_id", "joint", "seed")}
        row["max_open_fraction"] = {v: round(r["max_open_fraction"], 3) for v, r in runs.items()}
        row["success"] = {v: r["success"] for v, r in runs.items()}
        row["evaluator_max_open_fraction"] = round(e["max_open_fraction"], 3)
        row["reproduced"] = abs(runs["aotnet"]["max_open_fraction"] - e["max_open_fraction"]) < 1e-6
        row["lost_by"] = source_of(row["success"])
        rows.append(row)
        tqdm.write(f"{row['task']:24s} {row['object_id']:28s} {row['joint']:8s} seed {row['seed']:3d}  "
                   + "  ".join(f"{v} {row['max_open_fraction'][v]:.2f}" for v in VARIANTS) + f"  -> {row['lost_by']}")
    summary = dict(Counter(r["lost_by"] for r in rows))
    out = {"results": str(cfg.results), "episodes": rows, "summary": summary,
           "reproduced": sum(r["reproduced"] for r in rows), "meta": run_record(time.perf_counter() - t0)}
    print(f"{len(rows)} failed episodes: " + ", ".join(f"{k} {n}" for k, n in sorted(summary.items()))
          + f"; the evaluator's opening reproduced in {out['reproduced']}")
    if cfg.out is not None:
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
        cfg.out.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {cfg.out}")
    return out


if __name__ == "__main__":
    main(tyro.cli(Config))
