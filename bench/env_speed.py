"""Env speed: make / reset / step rates of AOT/OpenDoor-v0 per obs mode beside ManiSkill's PushCube-v1
(state obs, same physx_cpu backend), resident memory, and memory growth over many resets.

    python bench/env_speed.py [--resets 1000] [--steps 300] [--out results/bench/env_speed.json]

Targets (issue 4): step rate in raw/raw_jp >= 0.8x PushCube-v1's; reset (both renders included)
< 0.5 s after the first; memory growth over the resets < 10%.

Step rates are timed in `rounds` interleaved rounds (every env steps `steps` random actions per
round), in wall-clock and in this process's CPU time: the machine is shared, so load drifts, and
interleaving exposes every env to the same drift. Only `env.step` is timed (an episode's end
resets the env, off the clock: resets are timed on their own). Each env reports its median round;
each ratio is the median of the per-round ratios. PushCube-v1 runs its default `pd_joint_delta_pos` arm controller
(the reference of the target) and, as a second reference, `pd_ee_delta_pose`, the controller family
of the AOT envs, whose IK and pose algebra cost more per step than the joint-space controller.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro

import aot_envs  # noqa: F401
import mani_skill.envs  # noqa: F401  (registers PushCube-v1)
from agents.provenance import run_record
from aot_envs.assets.sources import DEV_DATASET_DIR as DEV


@dataclass
class Args:
    env_id: str = "AOT/OpenDoor-v0"
    """The AOT env measured."""
    modes: tuple[str, ...] = ("raw", "raw_jp", "aot_gt", "aot")
    """Observation modes measured (a mode that cannot be built is reported with its error). `aot`
    resets include AOTNet's perception of the two clouds."""
    steps: int = 300
    """Steps timed per env and round (random actions)."""
    rounds: int = 5
    """Interleaved rounds of step timing."""
    resets: int = 1000
    """Consecutive resets for the memory-growth measurement (raw mode)."""
    timed_resets: int = 20
    """Resets timed per mode (after the first)."""
    source: str = "auto"
    """`procedural`, `partnet` (the dev objects) or `auto` (procedural if it can be built)."""
    out: Path = Path("results/bench/env_speed.json")


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def source_kwargs(source: str) -> dict:
    if source in ("auto", "procedural"):
        try:
            from aot_envs.assets.sources import list_instances

            if list_instances("procedural", "test"):
                return dict(asset_source="procedural")
        except Exception as e:
            if source == "procedural":
                raise
            print(f"procedural set unavailable ({type(e).__name__}: {e}); using {DEV}")
    return dict(asset_source="partnet", dataset_dir=str(DEV))


def time_env(make, resets: int, seed: int = 0) -> dict:
    """Make and reset timings of one env; the env and the reset options that keep its instance."""
    t0 = time.perf_counter()
    env = make()
    make_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, info = env.reset(seed=seed)
    first_reset_s = time.perf_counter() - t0
    keep = {}
    if isinstance(info, dict) and "object_id" in info:
        keep = dict(options={"object_id": info["object_id"], "joint": info["joint"]})
    t0 = time.perf_counter()
    for i in range(resets):
        env.reset(seed=seed + 1 + i, **keep)
    reset_s = (time.perf_counter() - t0) / max(resets, 1)
    return dict(env=env, keep=keep, make_s=make_s, first_reset_s=first_reset_s, reset_s=reset_s,
                reset_hz=1 / reset_s)


def step_rates(envs: dict[str, tuple], steps: int, rounds: int, seed: int = 0) -> dict[str, dict]:
    """Per env, the wall and CPU step rates (Hz) of each of `rounds` interleaved rounds."""
    rates = {name: dict(wall=[], cpu=[]) for name in envs}
    for r in range(rounds):
        for name, (env, keep) in envs.items():
            actions = np.random.RandomState(r).uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
            env.reset(seed=seed + r, **keep)
            wall = cpu = 0.0
            for a in actions:
                w, c = time.perf_counter(), time.process_time()
                _, _, terminated, truncated, _ = env.step(a)
                wall, cpu = wall + time.perf_counter() - w, cpu + time.process_time() - c
                if terminated or truncated:  # resets are timed separately: not part of the step rate
                    env.reset(seed=seed + r, **keep)
            rates[name]["wall"].append(steps / wall)
            rates[name]["cpu"].append(steps / max(cpu, 1e-9))
    return rates


def step_summary(rates: dict, ref: dict | None) -> dict:
    """Median rates, and the median per-round ratios to `ref`'s rates."""
    out = dict(step_hz=statistics.median(rates["wall"]), step_hz_cpu=statistics.median(rates["cpu"]))
    if ref is not None:
        for clock, suffix in (("wall", ""), ("cpu", "_cpu")):
            out[f"step_ratio_vs_pushcube{suffix}"] = statistics.median(
                a / b for a, b in zip(rates[clock], ref[clock]))
    return out


def main(args: Args) -> dict:
    started = time.perf_counter()
    src = source_kwargs(args.source)
    result = dict(config={k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()},
                  source=src, machine=dict(platform=platform.platform(), cpus=os.cpu_count()),
                  rss_mb_start=rss_mb())
    references = {
        "PushCube-v1_state": {},
        "PushCube-v1_state_pd_ee_delta_pose": dict(control_mode="pd_ee_delta_pose"),
    }
    timed: dict[str, dict] = {}
    for name, extra in references.items():
        timed[name] = time_env(lambda: gym.make("PushCube-v1", obs_mode="state", sim_backend="physx_cpu",
                                                num_envs=1, **extra), args.timed_resets)
    modes = {}
    for mode in args.modes:
        try:
            timed[mode] = time_env(lambda: gym.make(args.env_id, obs_mode=mode, **src), args.timed_resets)
        except Exception as e:  # report, don't hide
            modes[mode] = dict(error=f"{type(e).__name__}: {e}")
            print(mode, modes[mode])
    load_before = os.getloadavg()[0]
    rates = step_rates({name: (t["env"], t["keep"]) for name, t in timed.items()}, args.steps, args.rounds)
    result["load_avg_1min"] = dict(before_steps=load_before, after_steps=os.getloadavg()[0])
    ref_rates = rates["PushCube-v1_state"]
    for name in references:
        summary = {k: v for k, v in timed[name].items() if k not in ("env", "keep")}
        result[name] = summary | step_summary(rates[name], None if name == "PushCube-v1_state" else ref_rates)
        print(name, result[name])
    raw_env = None
    for mode in args.modes:
        if mode not in timed:
            continue
        t = timed[mode]
        r = {k: v for k, v in t.items() if k not in ("env", "keep")} | step_summary(rates[mode], ref_rates)
        r["reset_under_0.5s"] = r["reset_s"] < 0.5
        modes[mode] = r
        print(mode, r)
    result["modes"] = {m: modes[m] for m in args.modes if m in modes}
    for name, t in timed.items():
        if name == "raw":
            raw_env, raw_keep = t["env"], t["keep"]
        else:
            t["env"].close()
    if raw_env is not None and args.resets > 0:
        raw_env.reset(seed=0, **raw_keep)
        before = rss_mb()
        t0 = time.perf_counter()
        for i in range(args.resets):
            raw_env.reset(seed=i, **raw_keep)
        result["memory"] = dict(resets=args.resets, rss_mb_before=before, rss_mb_after=rss_mb(),
                                growth_fraction=(rss_mb() - before) / before,
                                mean_reset_s=(time.perf_counter() - t0) / args.resets)
        print("memory", result["memory"])
        raw_env.close()
    result["rss_mb_end"] = rss_mb()
    result["meta"] = run_record(time.perf_counter() - started)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
