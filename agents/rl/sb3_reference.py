"""The Stable-Baselines3 cross-check: SB3's own `SAC` on the `raw_jp` representation, unchanged envs.

    pip install -e '.[sb3]'                                  # stable-baselines3 is an optional extra
    python -m agents.rl.sb3_reference --steps 10000 --seed 0

It trains on the same multi-task train split as `train_rl.py` (`UniformMultiTaskEnv` over the 17
tasks), with our SAC's sizes and rates (256x256, batch 256, lr 3e-4, gamma 0.99, 1000 random
steps, one update per step). The only adapter is Gymnasium's own `FilterObservation` (`drop_clouds`),
which drops the goal clouds so SB3's `MultiInputPolicy` reads the same vectors as our `raw_jp` MLP.
SB3 cuts the return at the env's success terminations (we bootstrap through them:
`--loss.bootstrap-at-success`); that difference is left in, since this row is SB3 as users run it.

Writes `results/checkpoints/rl/sb3-sac__raw_jp.zip` (SB3's format) and `sb3-sac__raw_jp.json` (the
budget: steps, seed, wall time, command) for the evaluator's `sb3-sac/raw_jp` row.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

REPO = Path(__file__).resolve().parents[2]
CHECKPOINT = REPO / "results" / "checkpoints" / "rl" / "sb3-sac__raw_jp.zip"


def drop_clouds(env):
    """The env without its goal clouds (Gymnasium's own `FilterObservation`): the vectors left are
    the ones our `raw_jp` MLP reads (`agents.rl.factories.policy_keys`, clouds excluded)."""
    from gymnasium.wrappers import FilterObservation

    from agents.rl.encoders import is_cloud_shape

    keep = [k for k, space in env.observation_space.spaces.items() if not is_cloud_shape(space.shape)]
    return FilterObservation(env, keep)


@dataclass
class SB3Config:
    steps: int = 10_000
    """Env steps (the same budget as the torchrl rows: see docs/rl.md)."""
    seed: int = 0
    split: str = "train"
    out: Path = CHECKPOINT
    torch_threads: int = 1


def train(cfg: SB3Config, env=None, learning_starts: int = 1000, batch_size: int = 256) -> Path:
    """Train and save SB3's SAC on `env` (default: the 17 tasks' `raw_jp` train split, clouds dropped)."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from tqdm import tqdm

    from agents.rl.config import EnvConfig, TrainConfig
    from agents.rl.factories import make_gym_env

    class Progress(BaseCallback):  # SB3's own bar needs `rich`, which is not a dependency
        def _on_training_start(self):
            self.bar = tqdm(total=cfg.steps, unit="step", desc="sb3-sac/raw_jp", dynamic_ncols=True)

        def _on_step(self) -> bool:
            self.bar.update(1)
            return True

        def _on_training_end(self):
            self.bar.close()

    torch.set_num_threads(cfg.torch_threads)
    if env is None:
        env = drop_clouds(make_gym_env(TrainConfig(obs="raw_jp", env=EnvConfig(task="all")), cfg.split))
    env.reset(seed=cfg.seed)
    model = SAC("MultiInputPolicy", env, learning_rate=3e-4, buffer_size=200_000, learning_starts=learning_starts,
                batch_size=batch_size, gamma=0.99, policy_kwargs=dict(net_arch=[256, 256]), seed=cfg.seed, verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in /tmp per run
    start = time.perf_counter()
    model.learn(cfg.steps, callback=Progress())
    wall = time.perf_counter() - start
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = cfg.out.with_suffix(".tmp.zip")
    model.save(tmp)
    tmp.replace(cfg.out)  # atomic, as our checkpoints
    cfg.out.with_suffix(".json").write_text(json.dumps({
        "frames": cfg.steps, "updates": int(model._n_updates), "seed": cfg.seed, "wall_s": round(wall, 1),
        "command": f"python -m agents.rl.sb3_reference --steps {cfg.steps} --seed {cfg.seed}"}, indent=2))
    env.close()
    return cfg.out


class SB3Agent:
    """An evaluator `Agent` (`agents.evaluation.Agent`): the deterministic action of SB3's trained SAC."""

    def __init__(self, checkpoint: str | Path = CHECKPOINT):
        path = Path(checkpoint)
        if not path.exists():
            raise FileNotFoundError(f"no SB3 policy at {path}; train it: python -m agents.rl.sb3_reference")
        from stable_baselines3 import SAC

        self.model = SAC.load(path, device="cpu")
        self.keys = list(self.model.observation_space.spaces)

    def reset(self, obs: dict, info: dict) -> None:
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise KeyError(f"the observation lacks {missing}: make the env with obs_mode='raw_jp'")

    def act(self, obs: dict, info: dict) -> np.ndarray:
        action, _ = self.model.predict({k: np.asarray(obs[k]) for k in self.keys}, deterministic=True)
        return action


if __name__ == "__main__":
    print(train(tyro.cli(SB3Config)))
