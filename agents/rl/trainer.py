"""The one training loop of both algorithms: collect, store, update, log, evaluate, checkpoint.

SAC and TQC differ only in `make_loss` (and the critic's output size); everything here is shared.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss

from agents.rl import factories
from agents.rl.checkpoint import replay_contents, restore_replay, save_run
from agents.rl.cloud_bank import CLOUD_ID
from agents.rl.config import TrainConfig
from agents.rl.run_log import RunLog
from agents.rl.soft_update import ForeachSoftUpdate

MAX_EVAL_STEPS = 10_000
"""Guard on one evaluation episode's length; the env's own time limit ends it long before."""


def gradient_step(loss: SACLoss, optimizer: torch.optim.Optimizer, target_updater: ForeachSoftUpdate,
                  batch: TensorDictBase) -> TensorDictBase:
    """One gradient step of actor, critics and temperature, then the Polyak target update.

    One backward over the summed losses: torchrl detaches the critics in the actor loss and the
    target in the critic loss, so each network only gets its own loss's gradient.
    """
    losses = loss(batch)
    total = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    target_updater.step()
    return losses.detach()


def bootstrap_through_terminations(data: TensorDictBase) -> TensorDictBase:
    """The batch with `("next", "terminated")` cleared, so the losses' TD targets bootstrap from the
    next state everywhere; `("next", "done")` is kept (episodes still end and reset). The suite's
    envs terminate only at success (`LossConfig.bootstrap_at_success` says why not to cut there)."""
    data["next", "terminated"] = torch.zeros_like(data["next", "terminated"])
    return data


class Trainer:
    """Holds a run's networks, optimizer, replay buffer and counters; `train()` runs to `cfg.steps`."""

    def __init__(self, cfg: TrainConfig, run_dir: Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        probe = factories.make_env(cfg, cfg.env.train_split, seed=cfg.seed)
        self.actor, critic = factories.make_actor_critic(cfg, probe)
        vector_keys, cloud_keys = factories.observation_keys(probe)
        obs_spec, action_spec = probe.observation_spec_unbatched, probe.action_spec_unbatched
        # Saved with every checkpoint so `agents.rl.policy` can rebuild the actor without an env.
        self.observation_shapes = {k: tuple(obs_spec[k].shape) for k in vector_keys + cloud_keys}
        self.action_bounds = (action_spec.space.low.tolist(), action_spec.space.high.tolist())
        # Kept for in-process collection; worker processes make their own.
        self._train_env = probe if cfg.env.num_workers == 1 else None
        if self._train_env is None:
            probe.close()
        self.loss, self.target_updater = factories.make_loss(cfg, self.actor, critic)
        self.optimizer = factories.make_optimizer(cfg, self.loss)
        self.replay, self.cloud_bank = factories.make_replay_buffer(cfg, cloud_keys)
        self.frames = 0
        self.updates = 0
        self._eval_env = None

    # ------------------------------------------------------------------------------ one update
    def update(self, batch: TensorDictBase) -> TensorDictBase:
        self.updates += 1
        return gradient_step(self.loss, self.optimizer, self.target_updater, batch)

    def _referenced_cloud_ids(self) -> torch.Tensor:
        if len(self.replay) == 0:
            return torch.zeros(0, dtype=torch.int64)
        # The storage's own column (a view): reading it through the public API would copy every field.
        return self.replay.storage._storage.get(CLOUD_ID)[: len(self.replay)]

    # ------------------------------------------------------------------------------ evaluation
    def evaluate(self, episodes: int) -> dict[str, float]:
        """Success rate and return of the deterministic policy on `env.eval_split`, one env."""
        if self._eval_env is None:
            one_env = dataclasses.replace(self.cfg, env=dataclasses.replace(self.cfg.env, num_envs=1))
            self._eval_env = factories.make_env(one_env, self.cfg.env.eval_split, seed=self.cfg.seed + 10_000)
        successes, returns, lengths = [], [], []
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            for _ in range(episodes):
                rollout = self._eval_env.rollout(MAX_EVAL_STEPS, self.actor, break_when_any_done=True)
                successes.append(bool(rollout["next", factories.SUCCESS_KEY].any()))
                returns.append(float(rollout["next", "reward"].sum()))
                lengths.append(rollout.shape[-1])
        return {"eval/success_rate": float(np.mean(successes)), "eval/return": float(np.mean(returns)),
                "eval/episode_length": float(np.mean(lengths)), "eval/episodes": episodes}

    # ------------------------------------------------------------------------------ checkpoints
    def state(self) -> dict:
        return {"config": self.cfg.to_dict(), "frames": self.frames, "updates": self.updates,
                "loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict(),
                "observation_shapes": self.observation_shapes, "action_bounds": self.action_bounds,
                "cloud_bank": self.cloud_bank.state_dict(), "torch_rng": torch.get_rng_state(),
                "numpy_rng": np.random.get_state()}

    def save(self) -> None:
        save_run(self.run_dir, self.state(), replay_contents(self.replay))

    def restore(self, state: dict, replay_state: dict | None) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.frames, self.updates = state["frames"], state["updates"]
        torch.set_rng_state(state["torch_rng"])
        np.random.set_state(state["numpy_rng"])
        if replay_state is not None:
            restore_replay(self.replay, replay_state)
            self.cloud_bank.load_state_dict(state["cloud_bank"])

    # ------------------------------------------------------------------------------ the loop
    def train(self, log: RunLog) -> dict[str, float]:
        """Collect until `cfg.steps` env steps; returns the last evaluation's metrics."""
        cfg = self.cfg
        collector = factories.make_collector(cfg, self.actor, frames_done=self.frames, env=self._train_env)
        progress = _progress_bar(cfg, self.frames)
        warmup_left = max(cfg.collector.init_random_frames - self.frames, 0)
        # On multiples of each interval, counted from step 0: a resumed run logs, evaluates and
        # checkpoints at the steps an uninterrupted one would, so their curves line up.
        next_log = _next_multiple(self.frames, cfg.log.every)
        next_eval = _next_multiple(self.frames, cfg.eval.every) if cfg.eval.every > 0 else None
        next_ckpt = _next_multiple(self.frames, cfg.log.checkpoint_every)
        window: dict[str, list] = {"loss": [], "episode_reward": [], "success": [], "episode_length": []}
        timers = {"collect": 0.0, "update": 0.0, "eval": 0.0}
        start, tick = time.perf_counter(), time.perf_counter()
        last_eval: dict[str, float] = {}
        try:
            for data in collector:
                timers["collect"] += time.perf_counter() - tick
                data = data.reshape(-1)
                if cfg.loss.bootstrap_at_success:
                    data = bootstrap_through_terminations(data)
                new = data.numel()
                self.frames += new
                warmup_left = max(warmup_left - new, 0)
                self.replay.extend(self.cloud_bank.compress(data, self._referenced_cloud_ids))
                _episode_stats(data, window)
                tick = time.perf_counter()
                if warmup_left == 0 and len(self.replay) >= cfg.optim.batch_size:
                    for _ in range(max(int(round(new * cfg.optim.utd_ratio)), 1)):
                        window["loss"].append(self.update(self.replay.sample()))
                    collector.update_policy_weights_()
                timers["update"] += time.perf_counter() - tick
                progress.update(new)
                if self.frames >= next_log or self.frames >= cfg.steps:
                    log.write(self.frames, _train_record(window, self.updates, timers, start))
                    next_log += cfg.log.every
                if next_eval is not None and self.frames >= next_eval and self.frames < cfg.steps:
                    tick = time.perf_counter()
                    last_eval = self.evaluate(cfg.eval.episodes)
                    timers["eval"] += time.perf_counter() - tick
                    log.write(self.frames, last_eval)
                    next_eval += cfg.eval.every
                if self.frames >= next_ckpt and self.frames < cfg.steps:
                    self.save()
                    next_ckpt += cfg.log.checkpoint_every
                if self.frames >= cfg.steps:
                    break
                tick = time.perf_counter()
        finally:
            collector.shutdown()
            progress.close()
        tick = time.perf_counter()
        last_eval = self.evaluate(cfg.eval.episodes)
        timers["eval"] += time.perf_counter() - tick
        log.write(self.frames, {**last_eval, **{f"time/{k}_s": v for k, v in timers.items()}})
        self.save()
        if self._eval_env is not None:
            self._eval_env.close()
        return last_eval


def _next_multiple(frames: int, every: int) -> int:
    """The first multiple of `every` after `frames`."""
    return (frames // every + 1) * every


def _progress_bar(cfg: TrainConfig, initial: int):
    from tqdm import tqdm

    return tqdm(total=cfg.steps, initial=initial, disable=not cfg.log.progress_bar, unit="step",
                desc=f"{cfg.algo}/{cfg.obs}", dynamic_ncols=True)


def _episode_stats(data: TensorDictBase, window: dict[str, list]) -> None:
    """Append the finished episodes' return, length and success of a flat batch to `window`."""
    done = data["next", "done"].reshape(-1)
    if not done.any():
        return
    window["episode_reward"] += data["next", "episode_reward"].reshape(-1)[done].tolist()
    window["episode_length"] += data["next", "step_count"].reshape(-1)[done].tolist()
    window["success"] += data["next", factories.SUCCESS_KEY].reshape(-1)[done].float().tolist()


def _train_record(window: dict[str, list], updates: int, timers: dict[str, float], start: float) -> dict:
    record: dict[str, float] = {"train/updates": updates}
    if window["loss"]:
        losses = torch.stack([l.select("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
                              for l in window["loss"]]).float().mean()  # type: ignore[attr-defined]
        record.update({f"train/{k}": float(v) for k, v in losses.items()})
    for key in ("episode_reward", "episode_length", "success"):
        if window[key]:
            record[f"train/{key}"] = float(np.mean(window[key]))
    record["train/episodes"] = len(window["success"])
    elapsed = time.perf_counter() - start
    record.update({"time/elapsed_s": elapsed, **{f"time/{k}_s": v for k, v in timers.items()}})
    for v in window.values():
        v.clear()
    return record
