"""Measure AOTNet: training speed, held-out synthetic accuracy, and (where the suite exists) accuracy on
env-rendered objects. Writes `results/aotnet_eval.json` (merging: sections not run keep their old values).

    python bench/aotnet_eval.py                      # synthetic accuracy of the shipped weights
    python bench/aotnet_eval.py --sections speed     # samples/s of the default and paper encoders
    python bench/aotnet_eval.py --sections env --env-episodes 5   # procedural test split, 17 tasks
    python bench/aotnet_eval.py --sections env --asset-source partnet   # ../shared dev set

Every number is measured, never typed in. Targets (issue 5) are checked in the env section's notes.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.aotnet import aot_adapter as aot  # noqa: E402
from agents.aotnet import data as synth  # noqa: E402
from agents.aotnet.encoder import EncoderConfig  # noqa: E402
from agents.aotnet.losses import geometric_loss, kinematic_loss  # noqa: E402
from agents.aotnet.metrics import angle_deg, geometric_metrics, kinematic_metrics, mask_iou, point_line_distance  # noqa: E402
from agents.aotnet.model import build  # noqa: E402
from agents.aotnet.perceive import (PERCEPTION_THREADS, WEIGHTS_DIR, load_default_model, network_joints,  # noqa: E402
                                     perceive, preferred)
from agents.aotnet.refine import refine, refine_joint  # noqa: E402
from agents.provenance import git_commit, run_record  # noqa: E402

Section = Literal["speed", "synthetic", "env"]

TARGETS = {"joint_type_accuracy": 0.98, "axis_error_deg_median": 5.0, "pivot_error_m_median": 0.03,
           "grasp_on_part_rate": 0.95, "latency_s_median": 0.150}


@dataclass
class EvalConfig:
    sections: tuple[Section, ...] = ("synthetic",)
    """Which measurements to run."""
    out: Path = ROOT / "results" / "aotnet_eval.json"
    """Result file (merged section by section)."""
    weights: Path = WEIGHTS_DIR
    """Folder of the weights to evaluate."""
    seed: int = 0
    """Training seed of the weights: held-out batches use `data.held_out_seed(seed)`."""
    synthetic_batches: int = 4
    """Held-out batches per network."""
    batch_size: int = 32
    """Samples per held-out batch."""
    refine_steps: int = 20
    """Test-time refinement steps measured against no refinement (0 skips that measurement)."""
    refine_samples: int = 32
    """Held-out geometric samples refined (refinement runs one sample at a time)."""
    speed_steps: int = 3
    """Timed training steps per configuration (after one warm-up step)."""
    speed_batch: int = 8
    """Batch size of the timed steps."""
    threads: int | None = None
    """torch threads (default: torch's choice)."""
    env_episodes: int = 3
    """Episodes (objects) per task in the env section."""
    tasks: tuple[str, ...] = ()
    """Task names for the env section (empty: all 17)."""
    env_refine_steps: int = 0
    """Test-time refinement steps in the env section (its result key gets `_refined` when > 0)."""
    asset_source: str = "procedural"
    """Env assets: `procedural` (test split) or `partnet` (the ../shared dev set by default)."""
    dataset_dir: Path | None = None
    """PartNet-Mobility folder for `--asset-source partnet` (default: $AOT_DEV_DATA or ../shared/partnet_mobility_dev)."""
    split: str = "test"
    """Asset split."""
    grasp_tolerance_m: float = 0.02
    """A grasp is on the moving part when its centre is within this distance of the part's surface."""


# ------------------------------------------------------------------------------------------------
def speed(cfg: EvalConfig) -> dict:
    """Training samples/s (data generation + forward + backward + step) per encoder preset and net."""
    res = {}
    for preset in ("default", "paper"):
        for net_kind in ("geometric", "kinematic"):
            torch.manual_seed(0)
            net = build(net_kind, EncoderConfig.preset(preset))
            opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
            times, data_times = [], []
            for i in range(cfg.speed_steps + 1):
                t0 = time.perf_counter()
                if net_kind == "geometric":
                    b = synth.geometric_batch(cfg.speed_batch, i)
                    t1 = time.perf_counter()
                    loss, _ = geometric_loss(net(b.cloud), b, net.names)
                else:
                    b = synth.kinematic_batch(cfg.speed_batch, i)
                    t1 = time.perf_counter()
                    loss, _ = kinematic_loss(net(b.initial, b.final), b)
                opt.zero_grad()
                loss.backward()
                opt.step()
                if i:  # the first step warms up allocators
                    times.append(time.perf_counter() - t0)
                    data_times.append(t1 - t0)
            res[f"{preset}/{net_kind}"] = {
                "samples_per_s": cfg.speed_batch / statistics.mean(times),
                "data_fraction": statistics.mean(data_times) / statistics.mean(times),
                "parameters": sum(p.numel() for p in net.parameters()),
                "encoder": asdict(EncoderConfig.preset(preset)),
            }
            print(f"speed {preset}/{net_kind}: {res[f'{preset}/{net_kind}']['samples_per_s']:.2f} samples/s")
    # The load average says whether other jobs shared the cores (it includes this run's own threads).
    res["note"] = (f"measured on {os.cpu_count()} CPU cores; batch {cfg.speed_batch}, torch threads "
                   f"{torch.get_num_threads()}, load average {os.getloadavg()[0]:.1f} at the end")
    return res


# ------------------------------------------------------------------------------------------------
def synthetic(cfg: EvalConfig) -> dict:
    """Held-out synthetic accuracy of the weights in `cfg.weights` (never-trained-on seeds)."""
    models = load_default_model(cfg.weights)
    seed = synth.held_out_seed(cfg.seed)
    res: dict = {"weights": str(cfg.weights.relative_to(ROOT) if cfg.weights.is_relative_to(ROOT) else cfg.weights)}
    for name in ("kinematic", "geometric"):
        meta = cfg.weights / f"{name}.json"
        if meta.is_file():
            m = json.loads(meta.read_text())
            res[f"{name}_weights"] = {k: m.get(k) for k in ("command", "seed", "steps", "batch_size", "wall_s", "git_commit")}

    with torch.no_grad():
        outs, batches = [], []
        for i in range(cfg.synthetic_batches):
            b = synth.kinematic_batch(cfg.batch_size, synth.batch_seed(seed, i))
            outs.append(models.kinematic(b.initial, b.final))
            batches.append(b)
    cat = lambda key, src: torch.cat([getattr(x, key) if not isinstance(x, dict) else x[key] for x in src])  # noqa: E731
    keys = ("logits", "axis", "pivot", "direction", "amount",
            *(k for k in ("matched_axis", "matched_pivot", "matched_direction") if k in outs[0]))
    kout = {k: cat(k, outs) for k in keys}
    res["kinematic"] = kinematic_metrics(kout, cat("kind", batches), cat("axis", batches), cat("pivot", batches))
    print("synthetic kinematic:", json.dumps(res["kinematic"]))
    if cfg.refine_steps:
        res["joint_refinement"] = _joint_refinement(cfg, kout, batches[0])

    res["perception_latency"] = _latency(models, seed)
    if models.geometric is None:
        res["geometric"] = {"error": f"no usable geometric weights in {cfg.weights}"}
        return res
    net = models.geometric
    per_template: dict[str, dict] = {}
    correct = total = 0
    refine_rows = []
    for i in range(cfg.synthetic_batches):
        b = synth.geometric_batch(cfg.batch_size, synth.batch_seed(seed, 1000 + i))
        with torch.no_grad():
            out = net(b.cloud)
        m = geometric_metrics(out, b.template_id, b.params, b.param_mask, net.names)
        correct += m["accuracy"] * cfg.batch_size
        total += cfg.batch_size
        for t, v in m["per_template"].items():
            acc = per_template.setdefault(t, {"n": 0, "correct": 0.0, "param_abs_error_sum": 0.0})
            acc["n"] += v["n"]
            acc["correct"] += v["accuracy"] * v["n"]
            acc["param_abs_error_sum"] += v["param_abs_error"] * v["n"]
        if cfg.refine_steps and len(refine_rows) < cfg.refine_samples:
            refine_rows.append((b, out))
    res["geometric"] = {
        "accuracy": correct / total,
        "per_template": {t: {"n": v["n"], "accuracy": v["correct"] / v["n"],
                             "param_abs_error": v["param_abs_error_sum"] / v["n"]} for t, v in sorted(per_template.items())},
        "param_abs_error_note": "mean |predicted - true| over the true template's parameters, the "
                                "template's units (m for lengths, rad for angles), using the true class's head",
    }
    print("synthetic geometric accuracy:", res["geometric"]["accuracy"])
    if cfg.refine_steps:
        res["refinement"] = _refinement(cfg, net, refine_rows)
    return res


def _latency(models, seed: int, repeats: int = 5) -> dict:
    """Wall time of `perceive` on a pair of 2048-point clouds: a static floor plus a moved AOT instance."""
    b = synth.kinematic_batch(1, synth.batch_seed(seed, 99), synth.DataConfig(points=1024))
    g = torch.Generator().manual_seed(seed)
    lo, hi = b.initial[0].min(0).values, b.initial[0].max(0).values
    floor = lambda: torch.cat([lo[:2] - 0.3 + (hi[:2] - lo[:2] + 0.6) * torch.rand(1024, 2, generator=g),  # noqa: E731
                               torch.full((1024, 1), float(lo[2]) - 0.02)], -1)
    initial, final = torch.cat([floor(), b.initial[0]]), torch.cat([floor(), b.final[0]])
    perceive(initial, final, models, memo=False)  # warm-up
    times = [perceive(initial, final, models, memo=False).latency_s for _ in range(repeats)]
    return {"points_per_cloud": int(initial.shape[0]), "latency_s_median": statistics.median(times),
            "torch_threads": PERCEPTION_THREADS, "load_average": os.getloadavg()[0]}


def _joint_refinement(cfg: EvalConfig, out: dict, b) -> dict:
    """Axis/direction and pivot errors before/after `refine_joint` on the first held-out pairs, using the
    network's predicted joint type (pairs whose type it got wrong are skipped)."""
    rows = {"axis_error_deg": ([], []), "pivot_error_m": ([], []), "direction_error_deg": ([], [])}
    secs = []
    for j in range(min(cfg.refine_samples, b.initial.shape[0])):
        kind = int(b.kind[j])
        if int(out["logits"][j].argmax()) != kind:
            continue
        rev = kind == synth.REVOLUTE
        axis0 = out["axis"][j] if rev else out["direction"][j]
        amount = float(out["amount"][j, 0 if rev else 1]) if "amount" in out else 0.5
        t0 = time.perf_counter()
        axis1, pivot1, _ = refine_joint("revolute" if rev else "prismatic", axis0, out["pivot"][j] if rev else None,
                                        amount, b.initial[j], b.final[j], steps=cfg.refine_steps)
        secs.append(time.perf_counter() - t0)
        key = "axis_error_deg" if rev else "direction_error_deg"
        rows[key][0].append(float(angle_deg(axis0[None], b.axis[j][None])))
        rows[key][1].append(float(angle_deg(axis1[None], b.axis[j][None])))
        if rev:
            line = lambda p: float(point_line_distance(p[None], b.pivot[j][None], b.axis[j][None]))  # noqa: E731
            rows["pivot_error_m"][0].append(line(out["pivot"][j]))
            rows["pivot_error_m"][1].append(line(pivot1))
    res = {"steps": cfg.refine_steps, "seconds_per_pair_median": statistics.median(secs) if secs else math.nan}
    for key, (before, after) in rows.items():
        res[key] = {"n": len(before), "median_before": statistics.median(before) if before else math.nan,
                    "median_after": statistics.median(after) if after else math.nan}
    return res


def _refinement(cfg: EvalConfig, net, rows) -> dict:
    """Point2Mesh and parameter error before/after `refine_steps` of test-time refinement."""
    before, after, pe_before, pe_after, secs = [], [], [], [], []
    n = 0
    for b, out in rows:
        for j in range(b.cloud.shape[0]):
            if n >= cfg.refine_samples:
                break
            t = int(b.template_id[j])
            name, k = net.names[t], aot.template(net.names[t]).num_params
            p0, m0 = out["params"][j, t, :k], out["pose"][j, t]
            cloud = b.cloud[j]
            t0 = time.perf_counter()
            p1, m1 = refine(name, p0, m0, cloud, steps=cfg.refine_steps)
            secs.append(time.perf_counter() - t0)
            with torch.no_grad():
                before.append(float(aot.point2mesh(name, p0[None], m0[None], cloud[None])))
                after.append(float(aot.point2mesh(name, p1[None], m1[None], cloud[None])))
            true = b.params[j, :k]
            pe_before.append(float((p0 - true).abs().mean()))
            pe_after.append(float((p1 - true).abs().mean()))
            n += 1
    return {"steps": cfg.refine_steps, "samples": n,
            "point2mesh_m_before_median": statistics.median(before), "point2mesh_m_after_median": statistics.median(after),
            "param_abs_error_before_mean": statistics.mean(pe_before), "param_abs_error_after_mean": statistics.mean(pe_after),
            "seconds_per_instance_median": statistics.median(secs)}


# ------------------------------------------------------------------------------------------------
def env_section(cfg: EvalConfig) -> dict:
    """Perception against the URDF's ground truth on env-rendered objects of all 17 tasks."""
    try:
        import gymnasium as gym

        import aot_envs  # noqa: F401  (registers AOT/*)
        from aot_envs.tasks import TASKS
    except Exception as e:  # the suite is being written in parallel
        return {"error": f"the env suite is not importable: {type(e).__name__}: {e}"}
    models = load_default_model(cfg.weights)
    dataset_dir = cfg.dataset_dir
    if dataset_dir is None and cfg.asset_source == "partnet":
        from aot_envs.assets.sources import DEV_DATASET_DIR

        dataset_dir = DEV_DATASET_DIR
    per_task, rows = {}, []
    tasks = [t for t in TASKS if not cfg.tasks or t.name in cfg.tasks]
    progress = tqdm(total=len(tasks) * cfg.env_episodes, desc=f"env section ({cfg.asset_source})")
    for task in tasks:
        try:
            env = gym.make(task.env_id, obs_mode="raw_jp", asset_source=cfg.asset_source, split=cfg.split,
                           dataset_dir=None if dataset_dir is None else str(dataset_dir))
        except Exception as e:
            per_task[task.name] = {"error": f"{type(e).__name__}: {e}"}
            continue
        task_rows = []
        for ep in range(cfg.env_episodes):
            try:
                obs, info = env.reset(seed=ep)
                task_rows.append(_episode(_sim_env(env), models, cfg, obs, info))
            except Exception as e:
                task_rows.append({"error": f"{type(e).__name__}: {e}", "trace": traceback.format_exc(limit=3)})
            progress.update()
        env.close()
        per_task[task.name] = _summarize([r for r in task_rows if "error" not in r])
        per_task[task.name]["errors"] = [r["error"] for r in task_rows if "error" in r]
        rows += [r for r in task_rows if "error" not in r]
    progress.close()
    overall = _summarize(rows)
    return {"notes": _training_note(cfg.weights), "asset_source": cfg.asset_source, "dataset_dir": None if dataset_dir is None else str(dataset_dir),
            "split": cfg.split, "episodes_per_task": cfg.env_episodes, "overall": overall,
            "per_task": per_task, "targets": _check_targets(overall)}


def _training_note(weights: Path) -> str:
    """Why targets may be missed, from the shipped weights' own records: how much training they had."""
    parts = []
    for name in ("kinematic", "geometric"):
        f = weights / f"{name}.json"
        if f.is_file():
            m = json.loads(f.read_text())
            parts.append(f"{name} net: {m['steps']} steps x {m['batch_size']} = {m['steps'] * m['batch_size']} "
                         f"synthetic samples in {m['wall_s']:.0f} s")
    return ("targets are checked under `targets` (gap = how far from the target). The env section measures the "
            "whole perception pipeline: visibility-aware segmentation and the joint fit started from the "
            "kinematic net's estimate. The shipped weights' training: " + "; ".join(parts)
            + " (the networks alone are measured in the synthetic section); see docs/aotnet.md.")


def _sim_env(env):
    """The ManiSkill task behind a gymnasium wrapper (`AOTGymEnv.sim_env`), or the env itself."""
    u = env.unwrapped
    return getattr(u, "sim_env", u)


def _episode(env, models, cfg: EvalConfig, obs: dict, info: dict) -> dict:
    """One reset's perception against the simulator's ground truth. `grasp_on_part` is the grasp the
    AOTNet policy grounds (what it will close on); `aot_grasp_on_part`, the best of the geometric
    AOT's own grasps."""
    from agents.aotnet.policy import AOTNetAgent
    from agents.evaluation import grasp_on_part

    spec = env.joint_spec_world()
    initial = torch.as_tensor(env.cloud_initial, dtype=torch.float32)
    final = torch.as_tensor(env.cloud_final, dtype=torch.float32)
    eye = torch.as_tensor(env.camera_eye, dtype=torch.float32)
    p = perceive(initial, final, models, eye=eye, refine_steps=cfg.env_refine_steps)
    true_type = "revolute" if spec["joint_type"][0] > 0.5 else "prismatic"
    axis = torch.as_tensor(spec["joint_axis"], dtype=torch.float32)
    axis = axis / axis.norm()
    pivot = torch.as_tensor(spec["joint_pivot"], dtype=torch.float32)
    row = {"type_correct": p.kinematic.template == true_type, "true_type": true_type, "latency_s": p.latency_s,
           "low_confidence": p.low_confidence}
    if true_type == "revolute" and p.kinematic.template == "revolute":
        row["axis_error_deg"] = float(angle_deg(p.kinematic.axis[None], axis[None], signed=False)[0])
        row["pivot_error_m"] = float(point_line_distance(p.kinematic.pivot[None], pivot[None], axis[None])[0])
    if true_type == "prismatic" and p.kinematic.template == "prismatic":
        row["direction_error_deg"] = float(angle_deg(p.kinematic.axis[None], axis[None], signed=False)[0])
    row |= _network_row(models.kinematic, initial[p.moving_mask], final[p.final_moving_mask], true_type, axis, pivot)
    if p.geometric is not None:
        grasps = aot.template(p.geometric.template).grasps(p.geometric.params[None], pose=p.geometric.pose[None])[0]
        part = env._part_points_world()[0].float().cpu()
        d = torch.cdist(grasps[:, :3, 3], part).min(1).values
        row["aot_grasp_on_part"] = bool(d.min() <= cfg.grasp_tolerance_m)
    if cfg.env_refine_steps == 0:  # the policy perceives unrefined (the same call: answered from the memo)
        agent = AOTNetAgent(model=models)
        agent.reset(obs, info)
        row["grasp_on_part"] = grasp_on_part(env, agent.controller.grasp[:3, 3])
    if hasattr(env, "cloud_part_mask") and p.moving_mask is not None:
        truth = torch.as_tensor(env.cloud_part_mask[0], dtype=torch.bool)
        row["segmentation_iou"] = mask_iou(truth, p.moving_mask)
    return row


def _network_row(net, part0, part1, true_type: str, axis, pivot) -> dict:
    """The kinematic network alone on the perceived part's placements: its joint type, and its
    estimate of the true template's joint whatever type it chose (the joint fit decides the type)."""
    if not (len(part0) and len(part1)):
        return {}
    joints = network_joints(net, part0, part1)
    est = joints[true_type]
    row = {"network_type_correct": preferred(joints).template == true_type}
    if true_type == "revolute":
        row["network_axis_error_deg"] = float(angle_deg(est.axis[None], axis[None], signed=False)[0])
        row["network_pivot_error_m"] = float(point_line_distance(est.pivot[None], pivot[None], axis[None])[0])
    else:
        row["network_direction_error_deg"] = float(angle_deg(est.axis[None], axis[None], signed=False)[0])
    return row


def _summarize(rows: list[dict]) -> dict:
    def med(key):
        v = [r[key] for r in rows if key in r]
        return statistics.median(v) if v else math.nan

    def rate(key):
        v = [r[key] for r in rows if key in r]
        return sum(v) / len(v) if v else math.nan

    return {"n": len(rows), "joint_type_accuracy": rate("type_correct"), "axis_error_deg_median": med("axis_error_deg"),
            "pivot_error_m_median": med("pivot_error_m"), "direction_error_deg_median": med("direction_error_deg"),
            "grasp_on_part_rate": rate("grasp_on_part"), "aot_grasp_on_part_rate": rate("aot_grasp_on_part"),
            "segmentation_iou_median": med("segmentation_iou"),
            "latency_s_median": med("latency_s"), "low_confidence_rate": rate("low_confidence"),
            "network_joint_type_accuracy": rate("network_type_correct"),
            "network_axis_error_deg_median": med("network_axis_error_deg"),
            "network_pivot_error_m_median": med("network_pivot_error_m"),
            "network_direction_error_deg_median": med("network_direction_error_deg")}


def _check_targets(overall: dict) -> dict:
    out = {}
    for key, target in TARGETS.items():
        v = overall.get(key, math.nan)
        higher_is_better = key.endswith(("accuracy", "rate"))
        met = (v >= target) if higher_is_better else (v <= target)
        out[key] = {"target": target, "measured": v, "met": bool(met) if not math.isnan(v) else None,
                    "gap": (target - v) if higher_is_better else (v - target)}
    return out


def _finite(x):
    """NaN -> None, recursively (NaN is not JSON)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return None if isinstance(x, float) and math.isnan(x) else x


def machine_reference_ms(repeats: int = 100) -> float:
    """The machine's speed at the time, to read latencies by: the median ms of the joint fit's main
    operation alone (a k-d tree query of 8 x 384 points into 384, seeded, one thread). In session 17
    it measured 1.3 ms and, an hour later with nothing else running, 3.7 ms: this workplace's
    machines slow down that much, and perception latency follows (0.14 s and 0.46 s)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    tree, query = cKDTree(rng.standard_normal((384, 3))), rng.standard_normal((8 * 384, 3))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tree.query(query)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


# ------------------------------------------------------------------------------------------------
def main(cfg: EvalConfig) -> dict:
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    result = json.loads(cfg.out.read_text()) if cfg.out.is_file() else {}
    runners = {"speed": speed, "synthetic": synthetic, "env": env_section}
    for section in cfg.sections:
        t0, reference_before = time.perf_counter(), machine_reference_ms()
        key = section if section != "env" else f"env_{cfg.asset_source}" + ("_refined" if cfg.env_refine_steps else "")
        # Each section records its own run: sections are re-run one at a time, on different commits.
        result[key] = runners[section](cfg) | run_record(time.perf_counter() - t0) | {
            "machine_reference_ms": {"before": reference_before, "after": machine_reference_ms()}}
    result["meta"] = {"git_commit": git_commit(), "torch_threads": torch.get_num_threads(),
                      "templates": aot.geometric_names(), "config": json.loads(json.dumps(asdict(cfg), default=str))}
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = cfg.out.with_name(cfg.out.name + ".tmp")
    tmp.write_text(json.dumps(_finite(result), indent=2, default=str))
    os.replace(tmp, cfg.out)
    print(f"wrote {cfg.out}")
    return result


if __name__ == "__main__":
    main(tyro.cli(EvalConfig))
