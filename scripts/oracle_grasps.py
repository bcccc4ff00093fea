"""The oracle's ranked grasps on one instance, each tried as the episode's grasp, or one traced step by step.

A developer's tool for changing the grasp grounding (`agents/oracle.py`) or the controller
(`agents/controller.py`): it tells whether a lost instance lacks a grasp that works or ranks it too
low, and where in the episode a grasp goes wrong.

    python scripts/oracle_grasps.py rank --key proc_Switch_100003:joint_1
    python scripts/oracle_grasps.py try --key proc_Switch_100003:joint_1 --top 3
    python scripts/oracle_grasps.py trace --key proc_Switch_100016:joint_2 --grasp 0 --every 4

`--key` is `<object_id>:<joint>` as `bench/oracle_solvability.py` names instances (a `proc_` id is
procedural, any other a PartNet-Mobility id under `--dataset-dir`). `rank` prints `ground_grasps`'
list, best first, with what ranks it: the gripper's collisions on its way in (`gripper_collisions`,
the ground counting as every point) and those of its opening path (`path_collisions`). `try` resets
the instance with `--seed` before each grasp and runs the controller with it alone, as the oracle
runs its best; `trace` prints one grasp's controller stage, travel, regrasps, TCP position and the
part's opening every `--every` steps.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


@dataclass
class Rank:
    key: str
    """`<object_id>:<joint>` (e.g. `proc_Switch_100003:joint_1`)."""
    seed: int = 0
    dataset_dir: str | None = None
    """PartNet-Mobility folder for a non-procedural key (default: ../shared/partnet_mobility_dev)."""


@dataclass
class Try(Rank):
    top: int = 5
    """Try the first this many grasps of the ranking."""


@dataclass
class Trace(Rank):
    grasp: int = 0
    """Which grasp of the ranking (0 = the oracle's)."""
    every: int = 5
    """Print every this many steps (and the step that succeeds)."""


def _options(cfg: Rank) -> dict:
    """The reset options that name cfg.key's instance."""
    if ":" not in cfg.key:
        raise SystemExit(f"--key must be <object_id>:<joint>, got {cfg.key!r}")
    object_id, joint = cfg.key.split(":", 1)
    return {"object_id": object_id, "joint": joint}


def _instance(cfg: Rank):
    """(env, ground-truth kinematics, ranked grasps, the part's points, the rest of the object's) after
    resetting the instance with cfg.seed."""
    from agents import oracle
    from aot_envs import make_any_part_env

    options = _options(cfg)
    env = make_any_part_env("procedural" if options["object_id"].startswith("proc_") else "partnet", cfg.dataset_dir)
    env.reset(seed=cfg.seed, options=options)
    sim = env.unwrapped.sim_env
    kin = oracle.ground_truth_kinematics(sim)
    part, rest = oracle.part_points_world(sim), oracle.object_points_world(sim)
    grasps = oracle.ground_grasps(part, kin, sim.front, rest, oracle.handle_points_world(sim))
    return env, kin, grasps, part, rest


def _describe(g) -> str:
    rot, position = g.grasp[:3, :3], g.grasp[:3, 3]
    return (f"{g.kind:6s} {g.mode:5s} at {np.round(position, 3)} approach {np.round(rot[:, 2], 2)} "
            f"closing {np.round(rot[:, 1], 2)}")


def _run(env, cfg: Rank, g, kin, every: int = 0) -> dict:
    """One episode with grasp g alone; prints a line every `every` steps (0: none)."""
    from agents.controller import InteractionController

    obs, info = env.reset(seed=cfg.seed, options=_options(cfg))
    sim = env.unwrapped.sim_env
    controller = InteractionController(g.grasp, kin, mode=g.mode)
    best, success, steps = 0.0, False, 0
    while True:
        obs, _, terminated, truncated, info = env.step(controller.act(obs))
        steps += 1
        opened = float(info["open_fraction"])
        best, success = max(best, opened), success or bool(info["success"])
        if every and (steps % every == 0 or info["success"]):
            tcp = sim.agent.tcp.pose.p.numpy()[0]
            print(f"{steps:4d} {controller.stage:9s} travel {controller.estimated_travel:6.3f} regrasps {controller.regrasps} "
                  f"tcp {np.round(tcp, 3)} open {opened:.2f}")
        if terminated or truncated:
            break
    return dict(success=success, best=best, final=opened, steps=steps, regrasps=controller.regrasps)


def rank(cfg: Rank) -> None:
    from agents import oracle
    from agents.controller import ControllerConfig

    env, kin, grasps, part, rest = _instance(cfg)
    sim = env.unwrapped.sim_env
    blockers = oracle.IndexedPoints(np.concatenate([part, rest]))
    sweep = ControllerConfig().pregrasp_distance
    print(f"{cfg.key}: {kin.joint_type}, front {np.round(sim.front, 2)}, {len(grasps)} grasps")
    for i, g in enumerate(grasps):
        hits = oracle.gripper_collisions(g.grasp, blockers, sweep, closed=g.mode == "hook")
        hits = "ground" if hits > len(blockers) else hits
        print(f"{i:2d} {_describe(g)} | in {hits} path {oracle.path_collisions(g.grasp, kin, rest)}")


def try_grasps(cfg: Try) -> None:
    env, kin, grasps, *_ = _instance(cfg)
    for i, g in enumerate(grasps[:cfg.top]):
        r = _run(env, cfg, g, kin)
        print(f"{i:2d} {_describe(g)} -> {'OPENED' if r['success'] else 'lost  '} best {r['best']:.2f} "
              f"final {r['final']:.2f} regrasps {r['regrasps']}")


def trace(cfg: Trace) -> None:
    env, kin, grasps, *_ = _instance(cfg)
    if not 0 <= cfg.grasp < len(grasps):
        raise SystemExit(f"--grasp must be in [0, {len(grasps) - 1}] (the instance has {len(grasps)} grasps)")
    g = grasps[cfg.grasp]
    print(f"{cfg.key} grasp {cfg.grasp}: {_describe(g)}")
    r = _run(env, cfg, g, kin, every=max(1, cfg.every))
    print(f"{'OPENED' if r['success'] else 'lost'}: best {r['best']:.2f}, final {r['final']:.2f}, {r['steps']} steps")


def main(argv: list[str] | None = None) -> None:
    cfg = tyro.cli(Annotated[Rank, tyro.conf.subcommand("rank")] | Annotated[Try, tyro.conf.subcommand("try")]
                   | Annotated[Trace, tyro.conf.subcommand("trace")], args=argv)
    {Rank: rank, Try: try_grasps, Trace: trace}[type(cfg)](cfg)


if __name__ == "__main__":
    main()
