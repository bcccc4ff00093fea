"""Per-instance perception against the simulator's ground truth, on env clouds dumped once.

A developer's tool for changing perception: dump the goal clouds of an evaluation's episodes once
(rendering is the slow part), then re-run `perceive` on them after every change and compare.

    python scripts/perception_cases.py dump --eval results/eval_dev.json --out runs/dev_clouds.pt
    python scripts/perception_cases.py report --clouds runs/dev_clouds.pt [--only OpenDoor] > runs/dev.txt
    python scripts/perception_cases.py report --clouds runs/dev_clouds.pt --json-out runs/dev.jsonl
    python scripts/perception_cases.py view --clouds runs/dev_clouds.pt --key ToggleSwitch:102872 --out runs/switch.png
    python scripts/perception_cases.py threads --clouds runs/dev_clouds.pt

`dump` takes the `aotnet` episodes of an `evaluate.py` JSON (task, object, joint, seed; its config
gives the asset source) and saves each reset's clouds, camera position, joint and part mask.
`report` prints one line per instance: the joint type right or not, the axis (or direction) error,
the pivot error, the estimated motion against the joint's range, the part's true and found initial
points and their IoU; then the totals. `--json-out` also writes those rows as JSON lines, to compare
two versions of perception instance by instance. `view` draws one instance seen along its true joint
axis: both clouds near the part, the points segmentation found changed and those it kept as the
part, and the part's initial points carried by the true and by the perceived joint. `threads` runs
`perceive` with its independent stages side by side and one after the other (`agents/aotnet/
parallel.py`), alternating per instance: whether every answer is the same, and the median calls.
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


@dataclass
class View:
    clouds: Path
    """A dump written by `dump`."""
    key: str
    """The first instance whose key (task:object:joint:seed) contains this."""
    out: Path
    """The figure (PNG)."""
    radius: float = 0.1
    """Draw the points within this many metres of the true joint's pivot (revolute) or of the part."""


@dataclass
class Threads:
    clouds: Path
    """A dump written by `dump`."""
    rounds: int = 2
    """Calls per instance and way, alternated (the machine's speed drifts within minutes)."""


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


def _same_perception(a, b) -> bool:
    """Whether two `Perception`s give the same answer, to the bit (their latencies aside)."""
    tensors = [(a.kinematic.axis, b.kinematic.axis), (a.moving_mask, b.moving_mask),
               (a.final_moving_mask, b.final_moving_mask)]
    if a.kinematic.pivot is not None or b.kinematic.pivot is not None:
        tensors.append((a.kinematic.pivot, b.kinematic.pivot))
    if a.geometric is not None or b.geometric is not None:
        tensors += [(a.geometric.params, b.geometric.params), (a.geometric.pose, b.geometric.pose)]
    return (a.kinematic.template == b.kinematic.template and a.kinematic.range_estimate == b.kinematic.range_estimate
            and a.kinematic.confidence == b.kinematic.confidence and a.fit_cost_m == b.fit_cost_m
            and all(x is not None and y is not None and torch.equal(x, y) for x, y in tensors))


def threads(cfg: Threads) -> None:
    from agents.aotnet import parallel
    from agents.aotnet.perceive import load_default_model, perceive

    if cfg.rounds < 1:
        raise SystemExit(f"--rounds must be >= 1, got {cfg.rounds}")
    model = load_default_model()
    rows = torch.load(cfg.clouds)
    calls = {True: [], False: []}  # PARALLEL -> per instance, the mean call (s)
    same = 0
    before = parallel.PARALLEL
    try:
        for i, r in enumerate(rows):
            answers, times = {}, {True: [], False: []}
            for side_by_side in ((True, False) if i % 2 == 0 else (False, True)) * cfg.rounds:
                parallel.PARALLEL = side_by_side
                answers[side_by_side] = perceive(r["initial"], r["final"], model, eye=r["eye"], memo=False)
                times[side_by_side].append(answers[side_by_side].latency_s)
            same += _same_perception(answers[True], answers[False])
            for way in calls:
                calls[way].append(statistics.mean(times[way]))
    finally:
        parallel.PARALLEL = before
    if rows:
        ratio = statistics.median(b / a for a, b in zip(calls[False], calls[True]))
        print(f"identical {same}/{len(rows)}; median call side by side {statistics.median(calls[True]):.4f} s, "
              f"one after the other {statistics.median(calls[False]):.4f} s; median per-instance ratio {ratio:.3f}")


def view(cfg: View) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.aotnet.joint_fit import JointFit
    from agents.aotnet.perceive import load_default_model, perceive
    from agents.aotnet.segment import segment_moving

    rows = [r for r in torch.load(cfg.clouds) if cfg.key in r["key"]]
    if not rows:
        raise SystemExit(f"no instance of {cfg.clouds} has a key containing {cfg.key!r}")
    r = rows[0]
    initial, final, eye, spec = r["initial"], r["final"], r["eye"], r["spec"]
    p = perceive(initial, final, load_default_model(), eye=eye, memo=False)
    seg = segment_moving(initial, final, eye)
    revolute = bool(spec["joint_type"][0] > 0.5)
    axis = spec["joint_axis"].float() / spec["joint_axis"].float().norm()
    centre = spec["joint_pivot"].float() if revolute else initial[r["mask"]].mean(0)
    # Screen axes perpendicular to the true axis: (side, up) in the figure.
    helper = torch.tensor([0.0, 0.0, 1.0]) if abs(float(axis[2])) < 0.9 else torch.tensor([1.0, 0.0, 0.0])
    side = torch.linalg.cross(axis, helper)
    side = side / side.norm()
    up = torch.linalg.cross(axis, side)

    def carried(kind: str, direction: torch.Tensor, pivot: torch.Tensor, amount: float) -> torch.Tensor:
        """The part's initial points (P, 3) moved by a joint."""
        return JointFit(kind, direction.float(), pivot.float(), amount, cost=0.0, backward=False).move(part0)

    part0 = initial[p.moving_mask]
    k = p.kinematic
    true_amount = float(spec["joint_limits"][1] - spec["joint_limits"][0])  # the final cloud is at 100%
    moved = {"true joint": carried("revolute" if revolute else "prismatic", axis, centre, true_amount),
             f"perceived ({k.template})": carried(k.template, k.axis, k.pivot if k.pivot is not None else centre,
                                                  k.range_estimate)}
    fig, panels = plt.subplots(1, 2, figsize=(12, 6), sharex=True, sharey=True)
    for ax, name, cloud, changed, kept in ((panels[0], "initial", initial, seg.changed_initial, seg.initial_mask),
                                           (panels[1], "final", final, seg.changed_final, seg.final_mask)):
        near = (cloud - centre).norm(dim=1) < cfg.radius
        xy = torch.stack([(cloud - centre) @ side, (cloud - centre) @ up], 1)
        ax.scatter(*xy[near].T, s=2, c="0.8", label="cloud")
        ax.scatter(*xy[near & changed].T, s=5, c="orange", label="changed (no close neighbour in the other)")
        ax.scatter(*xy[near & kept].T, s=6, c="red", label="segmented as the part")
        if name == "final":
            for (label, pts), colour in zip(moved.items(), ("green", "blue")):
                ax.scatter((pts - centre) @ side, (pts - centre) @ up, s=4, c=colour, marker="x",
                           label=f"part's initial points, {label}")
        to_eye = torch.stack([(eye.float() - centre) @ side, (eye.float() - centre) @ up])
        tip = 0.5 * cfg.radius * to_eye / to_eye.norm().clamp_min(1e-9)  # the camera's direction in this view
        ax.quiver(0, 0, float(tip[0]), float(tip[1]), angles="xy", scale_units="xy", scale=1, color="purple", width=0.006)
        ax.set_title(f"{name} (purple arrow: towards the camera)")
        ax.set_aspect("equal")
        ax.set_xlabel("m")
        ax.legend(fontsize=7, loc="lower left")
    costs = ", ".join(f"{t} {100 * c:.2f} cm" for t, c in p.fit_cost_m.items())
    fig.suptitle(f"{r['key']}: true {'revolute' if revolute else 'prismatic'}, perceived {k.template}; fit costs {costs}\n"
                 "seen along the true joint axis" + (", centred on its pivot" if revolute else ""), fontsize=9)
    fig.tight_layout()
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(cfg.out, dpi=90)
    print(f"wrote {cfg.out}")


if __name__ == "__main__":
    cfg = tyro.cli(Annotated[Dump, tyro.conf.subcommand("dump")] | Annotated[Report, tyro.conf.subcommand("report")]
                   | Annotated[View, tyro.conf.subcommand("view")] | Annotated[Threads, tyro.conf.subcommand("threads")])
    {Dump: dump, Report: report, View: view, Threads: threads}[type(cfg)](cfg)
