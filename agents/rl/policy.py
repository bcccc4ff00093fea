"""A trained RL baseline as an evaluator `Agent` (`agents.evaluation.Agent`), and its small export.

`export_policy(run_dir, out)` writes what acting needs (config, observation shapes, actor weights:
no critics, optimizer or replay) to `results/checkpoints/rl/{algo}__{obs}.pt`, where the evaluator
looks for it; `load_policy(checkpoint)` reads that file (or a run's full `checkpoint.pt`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from agents.rl.checkpoint import atomic_save, resolve_checkpoint
from agents.rl.config import TrainConfig
from agents.rl.factories import make_actor_critic_from_specs, policy_keys
from agents.rl.run_log import read_log

ACTOR_PREFIX = "actor_network_params."


def _actor_state(loss_state: dict) -> dict:
    return {k[len(ACTOR_PREFIX):]: v for k, v in loss_state.items() if k.startswith(ACTOR_PREFIX)}


def export_policy(run_dir: str | Path, out: str | Path) -> Path:
    """Write the acting part of a run's checkpoint to `out` (atomic), and its training budget beside it
    (`out` with suffix `.json`: steps, updates, seed, wall time, run, command, and the commits its
    segments ran on, where its log recorded them) for the table."""
    checkpoint = resolve_checkpoint(run_dir)
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if "observation_shapes" not in state:
        raise ValueError(f"{run_dir} was saved without observation shapes; retrain or resume it once to re-save")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_save({key: state[key] for key in ("config", "frames", "updates", "observation_shapes", "action_bounds")}
                | {"actor": _actor_state(state["loss"])}, out)
    cfg = state["config"]
    records = read_log(checkpoint.parent)
    elapsed = [r["time/elapsed_s"] for r in records if "time/elapsed_s" in r]
    commits = [r["git_commit"] for r in records if r.get("event") in ("start", "resume") and r.get("git_commit")]
    out.with_suffix(".json").write_text(json.dumps({
        "frames": state["frames"], "updates": state["updates"], "seed": cfg["seed"],
        "wall_s": round(sum(_segment_ends(elapsed)), 1), "run": checkpoint.parent.name,
        "command": f"python train_rl.py --algo {cfg['algo']} --obs {cfg['obs']} --steps {state['frames']} "
                   f"--seed {cfg['seed']}"} | ({"trained_on_commits": commits} if commits else {}), indent=2))
    return out


def _segment_ends(elapsed: list[float]) -> list[float]:
    """The wall time of each training segment (a run and its resumes), from a log's running
    `time/elapsed_s`, which restarts at every resume."""
    return [a for a, b in zip(elapsed, elapsed[1:]) if b < a] + elapsed[-1:]


class RLAgent:
    """Deterministic (mean) action of a trained SAC/TQC actor for one unbatched observation."""

    def __init__(self, cfg: TrainConfig, observation_shapes: dict[str, tuple[int, ...]],
                 action_bounds: tuple[list[float], list[float]], actor_state: dict):
        obs_spec = Composite({k: Unbounded(tuple(s)) for k, s in observation_shapes.items()})
        low, high = (torch.tensor(b, dtype=torch.float32) for b in action_bounds)
        self.actor, _ = make_actor_critic_from_specs(cfg, obs_spec, Bounded(low, high, low.shape))
        # torchrl's parameter TensorDicts also hold non-persistent buffers (the cloud encoder's
        # fingerprint, rebuilt from its seed); the actor does not expect them back. Missing keys
        # still fail.
        expected = self.actor.state_dict().keys()
        self.actor.load_state_dict({k: v for k, v in actor_state.items() if k in expected})
        self.actor.eval()
        vectors, clouds = policy_keys(obs_spec)
        self.keys = vectors + clouds

    def reset(self, obs: dict, info: dict) -> None:
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise KeyError(f"the observation lacks {missing}: make the env with the obs_mode this policy was trained on")

    def act(self, obs: dict, info: dict) -> np.ndarray:
        td = TensorDict({k: torch.as_tensor(np.asarray(obs[k]), dtype=torch.float32) for k in self.keys}, [])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(td)["action"].numpy()


def load_policy(checkpoint: str | Path) -> RLAgent:
    """An `RLAgent` from an exported policy file or a run's `checkpoint.pt` / folder."""
    path = Path(checkpoint)
    if not path.exists():
        raise FileNotFoundError(f"no RL policy at {path}; train one (python train_rl.py ...) and export it "
                                "with agents.rl.policy.export_policy(run_dir, out)")
    state = torch.load(resolve_checkpoint(path), map_location="cpu", weights_only=False)
    actor = state["actor"] if "actor" in state else _actor_state(state["loss"])
    return RLAgent(TrainConfig.from_dict(state["config"]), state["observation_shapes"], state["action_bounds"], actor)
