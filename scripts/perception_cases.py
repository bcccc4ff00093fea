"""Per-instance perception against the simulator's ground truth, on env clouds dumped once.

A developer's tool for changing perception: dump the goal clouds of an evaluation's episodes once
(rendering is the slow part), then re-run `perceive` on them after every change and compare.

    python scripts/perception_cases.py dump --eval results/eval_dev.json --out runs/dev_clouds.pt
    python scripts/perception_cases.py report --clouds runs/dev_clouds.pt [--only OpenDoor] > runs/dev.txt
    python scripts/perception_cases.py report --clouds runs/dev_clouds.pt --json-out runs/dev.jsonl

`dump` takes the `aotnet` episodes of an `evaluate.py` JSON (task, object, joint, seed; its config
gives the asset source) and saves each reset's clouds, camera position, joint and part mask.
`report` prints one line per instance: the joint type right or not, the axis (or direction) error,
the pivot error, the estimated motion against the joint's range, the part's true and found initial
points and their IoU; then the totals. `--json-out` also writes those rows as JSON lines, to compare
two versions of perception instance by instance.
"""

from __future__ import annotations

import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import torch
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


@dataclass
class Dump:
    eval: Path
    """An `evaluate.py` results JSON whose `aotnet` episodes to dump."""
    out: Path
    """The dump (a torch file)."""


@dataclass
class Report:
    clouds: Path
    """A dump written by `dump`."""
    only: str = ""
    """Only instances whose key (task:object:joint:seed) contains this."""
    json_out: Path | None = None
    """Also write one JSON object per instance here (the printed numbers, unrounded)."""


def dump(cfg: Dump) -> None:
    from tqdm import tqdm

    from agents.evaluation import EnvSettings, make_suite_env

    result = json.loads(cfg.eval.read_text())
    episodes = [e for e in result["episodes"] if e["policy"] == "aotnet"]
    if not episodes:
        raise SystemExit(f"{cfg.eval} has no aotnet episodes")
    c = result["config"]
    settings = EnvSettings(asset_source=c["asset_source"], dataset_dir=c.get("dataset_dir"), split=c["split"],
                           num_points=c.get("num_points"))
    envs, rows = {}, []
    for e in tqdm(episodes, desc="dump"):
        if e["task"] not in envs:
            envs[e["task"]] = make_suite_env(e["task"], "raw_jp", settings)
        env = envs[e["task"]]
        env.reset(seed=e["seed"], options={"object_id": e["object_id"], "joint": e["joint"], "reconfigure": True})
        sim = env.unwrapped.sim_env
        rows.append({"key": f"{e['task']}:{e['object_id']}:{e['joint']}:{e['seed']}",
                     "initial": torch.as_tensor(sim.cloud_initial).float(), "final": torch.as_tensor(sim.cloud_final).float(),
                     "eye": torch.as_tensor(sim.camera_eye).float(), "mask": torch.as_tensor(sim.cloud_part_mask[0]).bool(),
                     "spec": {k: torch.as_tensor(v) for k, v in sim.joint_spec_world().items()}, "success": e["success"]})
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(rows, cfg.out)
    print(f"wrote {len(rows)} instances to {cfg.out}")


def report(cfg: Report) -> None:
    from agents.aotnet.metrics import mask_iou
    from agents.aotnet.perceive import load_default_model, perceive
    from agents.evaluation import joint_errors

    model = load_default_model()
    right, axes, pivots, ious = 0, [], [], []
    rows = [r for r in torch.load(cfg.clouds) if cfg.only in r["key"]]
    lines = []  # the JSON rows
    for r in rows:
        p = perceive(r["initial"], r["final"], model, eye=r["eye"])
        k = p.kinematic
        # As the AOTNet policy reports it: a slide's "pivot" is the moving part's centroid.
        pivot = k.pivot if k.pivot is not None else r["initial"][p.moving_mask].mean(0)
        e = joint_errors(r["spec"], {"estimated_joint_type": k.template, "estimated_axis": k.axis.tolist(),
                                     "estimated_pivot": pivot.tolist()})
        ok = e["joint_type_correct"]
        shown = ""
        if ok and "pivot_error_m" in e:
            pivots.append(e["pivot_error_m"])
            shown = f"pivot {100 * e['pivot_error_m']:5.1f} cm"
        truth, found = r["mask"], p.moving_mask
        iou = mask_iou(truth, found)
        right, ious = right + ok, ious + [iou]
        axes += [e["axis_error_deg"]] if ok else []
        true_range = float(r["spec"]["joint_limits"][1] - r["spec"]["joint_limits"][0])  # the final cloud is at 100%
        print(f"{r['key']:50s} {'ok ' if ok else 'BAD'} {e['true_joint_type'][:3]} axis {e['axis_error_deg']:5.1f} deg "
              f"{shown:14s} motion {k.range_estimate:5.2f}/{true_range:5.2f} "
              f"part {int(truth.sum()):4d} found {int(found.sum()):4d} IoU {iou:.2f} "
              f"episode {'won' if r['success'] else 'lost'}")
        lines.append(json.dumps(dict(e, key=r["key"], estimated_joint_type=k.template, estimated_motion=float(k.range_estimate),
                                     true_motion=true_range, part_points=int(truth.sum()), found_points=int(found.sum()),
                                     iou=float(iou), episode_won=bool(r["success"]))))
    if rows:
        print(f"joint type {right}/{len(rows)}; median axis {statistics.median(axes) if axes else float('nan'):.2f} deg; "
              f"median pivot {100 * statistics.median(pivots) if pivots else float('nan'):.2f} cm; mean IoU {statistics.mean(ious):.3f}")
    if cfg.json_out is not None:
        cfg.json_out.parent.mkdir(parents=True, exist_ok=True)
        cfg.json_out.write_text("".join(line + "\n" for line in lines))


if __name__ == "__main__":
    cfg = tyro.cli(Annotated[Dump, tyro.conf.subcommand("dump")] | Annotated[Report, tyro.conf.subcommand("report")])
    dump(cfg) if isinstance(cfg, Dump) else report(cfg)
