"""Learning sanity of the SAC baseline on the tests' stand-in env, beside Stable-Baselines3's SAC.

    python bench/rl_learning_sanity.py            # -> results/bench/rl_learning_sanity.json

The stand-in (`tests/rl_standin_env.py`) is solved by pushing along a direction its `raw_jp`
observation gives, and it terminates at success, like the suite's envs. Both learners get the same
budget and defaults; every 1,000 steps the deterministic policy is evaluated on 20 held-out
episodes. Ours runs twice: bootstrapping through success terminations (the default) and cutting
the return there (`--loss.no-bootstrap-at-success`, what SB3 does). See docs/rl.md, Known issues.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from agents.rl.run_log import read_log

REPO = Path(__file__).resolve().parents[1]
STEPS, EVERY, EPISODES, SEED = 5000, 1000, 20, 0
OUT = REPO / "results" / "bench" / "rl_learning_sanity.json"


def ours(bootstrap: bool) -> list[float]:
    """Eval success rates of `train_rl.py --algo sac --obs raw_jp` on the stand-in, every EVERY steps."""
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, str(REPO / "train_rl.py"), "--algo", "sac", "--obs", "raw_jp", "--steps", str(STEPS),
                "--seed", str(SEED), "--env.env-id", "rl_standin_env:AOTStandIn/OpenThing-v0",
                "--eval.every", str(EVERY), "--eval.episodes", str(EPISODES), "--log.root", tmp,
                "--run-name", "sanity", "--log.no-progress-bar", "--log.checkpoint-every", str(10 * STEPS)]
        if not bootstrap:
            args.append("--loss.no-bootstrap-at-success")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "tests"), str(REPO)]), PYTHONWARNINGS="ignore")
        subprocess.run(args, cwd=REPO, env=env, check=True, capture_output=True)
        records = read_log(Path(tmp) / "sanity")
    by_step = {r["step"]: r["eval/success_rate"] for r in records if "eval/success_rate" in r}
    return [by_step[s] for s in sorted(by_step)][: STEPS // EVERY]


def sb3() -> list[float]:
    """The same for SB3's SAC on the stand-in with the clouds dropped."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    sys.path.insert(0, str(REPO / "tests"))
    import rl_standin_env

    from agents.rl.sb3_reference import drop_clouds

    torch.set_num_threads(1)
    env = drop_clouds(gym.make(rl_standin_env.ENV_ID, obs_mode="raw_jp"))
    held_out = drop_clouds(gym.make(rl_standin_env.ENV_ID, obs_mode="raw_jp"))
    model = SAC("MultiInputPolicy", env, batch_size=256, learning_starts=1000, seed=SEED, verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in /tmp per run
    rates = []
    for _ in range(STEPS // EVERY):
        model.learn(EVERY, reset_num_timesteps=False)
        wins = []
        for e in range(EPISODES):
            obs, _ = held_out.reset(seed=10_000 + e)
            done = False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = held_out.step(action)
                done = terminated or truncated
            wins.append(bool(info["success"]))
        rates.append(float(np.mean(wins)))
    return rates


def main() -> dict:
    t0 = time.perf_counter()
    result = {
        "steps": list(range(EVERY, STEPS + 1, EVERY)),
        "ours_sac_bootstrap_at_success": ours(True),
        "ours_sac_cut_at_success": ours(False),
        "sb3_sac": sb3(),
        "episodes_per_eval": EPISODES, "seed": SEED,
        "command": "python bench/rl_learning_sanity.py",
    }
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
