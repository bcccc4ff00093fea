"""Env speed: make / reset / step rates of AOT/OpenDoor-v0 per obs mode beside ManiSkill's PushCube-v1
(state obs, same physx_cpu backend), resident memory, and memory growth over many resets.

    python bench/env_speed.py [--resets 1000] [--steps 300] [--out results/bench/env_speed.json]

Targets (issue 4): step rate in raw/raw_jp >= 0.8x PushCube-v1's; reset (both renders included)
< 0.5 s after the first; memory growth over the resets < 10%.
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro

import aot_envs  # noqa: F401
import mani_skill.envs  # noqa: F401  (registers PushCube-v1)

DEV = Path(os.environ.get("AOT_DEV_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "partnet_mobility_dev"))


@dataclass
class Args:
    env_id: str = "AOT/OpenDoor-v0"
    """The AOT env measured."""
    modes: tuple[str, ...] = ("raw", "raw_jp", "aot_gt")
    """Observation modes measured (a mode that cannot be built is reported with its error)."""
    steps: int = 300
    """Steps timed per env (random actions)."""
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


def time_env(make, steps: int, resets: int, seed: int = 0) -> dict:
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
    rng = np.random.RandomState(0)
    env.reset(seed=seed, **keep)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample() if rng is None else
                                                   rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        if terminated or truncated:
            env.reset(seed=seed, **keep)
    step_s = (time.perf_counter() - t0) / steps
    return dict(env=env, make_s=make_s, first_reset_s=first_reset_s, reset_s=reset_s,
                reset_hz=1 / reset_s, step_hz=1 / step_s, keep=keep)


def main(args: Args) -> dict:
    src = source_kwargs(args.source)
    result = dict(config={k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()},
                  source=src, machine=dict(platform=platform.platform(), cpus=os.cpu_count()),
                  rss_mb_start=rss_mb())
    ref = time_env(lambda: gym.make("PushCube-v1", obs_mode="state", sim_backend="physx_cpu", num_envs=1),
                   args.steps, args.timed_resets)
    ref["env"].close()
    result["PushCube-v1_state"] = {k: v for k, v in ref.items() if k not in ("env", "keep")}
    print("PushCube-v1", result["PushCube-v1_state"])
    modes = {}
    raw_env = None
    for mode in args.modes:
        try:
            r = time_env(lambda: gym.make(args.env_id, obs_mode=mode, **src), args.steps, args.timed_resets)
        except Exception as e:  # report, don't hide
            modes[mode] = dict(error=f"{type(e).__name__}: {e}")
            print(mode, modes[mode])
            continue
        env = r.pop("env")
        keep = r.pop("keep")
        r["step_ratio_vs_pushcube"] = r["step_hz"] / result["PushCube-v1_state"]["step_hz"]
        r["reset_under_0.5s"] = r["reset_s"] < 0.5
        modes[mode] = r
        print(mode, r)
        if mode == "raw":
            raw_env, raw_keep = env, keep
        else:
            env.close()
    result["modes"] = modes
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
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
