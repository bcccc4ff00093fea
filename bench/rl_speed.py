"""Update rate of the torchrl SAC and TQC baselines beside a minimal plain-torch SAC update.

    python bench/rl_speed.py            # writes results/bench/rl_speed.json

All use the same sizes: a flat observation of `OBS_DIM`, a `ACTION_DIM` action, actor and critics
with 256x256 hidden layers, batch 256; SAC has 2 critics, TQC 5 critics x 25 quantiles. The plain
update is timed with the default Adam (the issue's reference, `torchrl_sac_over_plain`) and with
PyTorch's fused Adam, which the trainer uses (`torchrl_sac_over_plain_fused_adam`). "torchrl" times `agents.rl.trainer.gradient_step` (what the trainer runs) on a batch sampled from
the replay buffer `make_replay_buffer` builds; "update only" reuses one batch. The methods are
timed in interleaved rounds (`UPDATES` updates each per round, `ROUNDS` rounds) and each reports its
best round: this machine is shared, so load drifts during a run, and interleaving exposes every
method to the same drift while the best round is the least disturbed one. Rates are reported per
wall-clock second (`wall`) and per CPU second of this process (`cpu`, robust to other jobs).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from agents.provenance import run_record
from agents.rl.config import NetworkConfig, OptimConfig, TrainConfig
from agents.rl.factories import make_actor_critic_from_specs, make_loss, make_optimizer, make_replay_buffer
from agents.rl.trainer import gradient_step

OBS_DIM, ACTION_DIM, BATCH, HIDDEN = 30, 7, 256, (256, 256)
UPDATES, WARMUP, ROUNDS = 20, 10, 6
THREADS = 1
"""The trainer's default `optim.torch_threads`."""
OUT = Path(__file__).resolve().parents[1] / "results" / "bench" / "rl_speed.json"


def best_rates(steps: dict, clock=time.perf_counter) -> dict[str, float]:
    """Updates per second of each `steps[name]()`: best of ROUNDS interleaved rounds, after a warm-up.

    `clock=time.process_time` counts only this process's CPU time: with one thread that is the
    update's own cost, free of the time spent waiting for a core on a loaded machine.
    """
    for step in steps.values():
        for _ in range(WARMUP):
            step()
    rates: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(ROUNDS):
        for name, step in steps.items():
            t = clock()
            for _ in range(UPDATES):
                step()
            rates[name].append(UPDATES / max(clock() - t, 1e-9))
    return {name: max(r) for name, r in rates.items()}


def transitions(n: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({
        "observation": torch.randn(n, OBS_DIM, generator=g),
        "action": torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
        "next": {"observation": torch.randn(n, OBS_DIM, generator=g), "reward": torch.randn(n, 1, generator=g),
                 "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool)},
    }, [n])


# ----------------------------------------------------------------- minimal plain-torch SAC
def mlp(i: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, HIDDEN[0]), nn.ReLU(), nn.Linear(HIDDEN[0], HIDDEN[1]), nn.ReLU(),
                         nn.Linear(HIDDEN[1], o))


def plain_sac_step_fn(data: TensorDict, fused_adam: bool = False):
    """A textbook SAC update (twin critics, tanh-Gaussian actor, learned temperature), no torchrl.

    `fused_adam`: PyTorch's fused Adam kernel, which `agents.rl.factories.make_optimizer` uses: the
    reference the issue asks for is the default Adam; this variant shows what the same kernel gives it.
    """
    torch.manual_seed(0)
    actor, q1, q2 = mlp(OBS_DIM, 2 * ACTION_DIM), mlp(OBS_DIM + ACTION_DIM, 1), mlp(OBS_DIM + ACTION_DIM, 1)
    q1_t, q2_t = mlp(OBS_DIM + ACTION_DIM, 1), mlp(OBS_DIM + ACTION_DIM, 1)
    q1_t.load_state_dict(q1.state_dict())
    q2_t.load_state_dict(q2.state_dict())
    log_alpha = torch.zeros((), requires_grad=True)
    opt = torch.optim.Adam([*actor.parameters(), *q1.parameters(), *q2.parameters(), log_alpha], lr=3e-4,
                           fused=fused_adam or None)
    critics, targets = [*q1.parameters(), *q2.parameters()], [*q1_t.parameters(), *q2_t.parameters()]
    obs_all, act_all = data["observation"], data["action"]
    next_all, rew_all = data["next", "observation"], data["next", "reward"]

    def sample(o):
        mu, pre = actor(o).chunk(2, -1)
        std = nn.functional.softplus(pre) + 1e-4
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return a, logp

    def step():
        idx = torch.randint(0, obs_all.shape[0], (BATCH,))
        o, a, o2, r = obs_all[idx], act_all[idx], next_all[idx], rew_all[idx].squeeze(-1)
        alpha = log_alpha.exp().detach()
        with torch.no_grad():
            a2, logp2 = sample(o2)
            x2 = torch.cat([o2, a2], -1)
            target = r + 0.99 * (torch.min(q1_t(x2), q2_t(x2)).squeeze(-1) - alpha * logp2)
        x = torch.cat([o, a], -1)
        loss_q = ((q1(x).squeeze(-1) - target) ** 2).mean() + ((q2(x).squeeze(-1) - target) ** 2).mean()
        a_new, logp = sample(o)
        for p in critics:
            p.requires_grad_(False)
        xn = torch.cat([o, a_new], -1)
        loss_pi = (alpha * logp - torch.min(q1(xn), q2(xn)).squeeze(-1)).mean()
        for p in critics:
            p.requires_grad_(True)
        loss_alpha = -(log_alpha * (logp.detach() - ACTION_DIM)).mean()
        opt.zero_grad(set_to_none=True)
        (loss_q + loss_pi + loss_alpha).backward()
        opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(targets, critics, 0.005)

    return step


# ----------------------------------------------------------------- torchrl (the trainer's update)
def torchrl_step_fns(algo: str, data: TensorDict):
    from torchrl.data import Bounded, Composite, Unbounded

    cfg = TrainConfig(algo=algo, network=NetworkConfig(hidden=HIDDEN, vector_hidden=()),
                      optim=OptimConfig(batch_size=BATCH))
    obs_spec = Composite({"observation": Unbounded((OBS_DIM,))})
    actor, critic = make_actor_critic_from_specs(cfg, obs_spec, Bounded(-1.0, 1.0, (ACTION_DIM,)))
    loss, updater = make_loss(cfg, actor, critic)
    opt = make_optimizer(cfg, loss)
    replay, _ = make_replay_buffer(cfg, [])
    replay.extend(data)
    fixed = replay.sample()
    return (lambda: gradient_step(loss, opt, updater, replay.sample()),
            lambda: gradient_step(loss, opt, updater, fixed))


def main() -> dict:
    started = time.perf_counter()
    threads = THREADS
    torch.set_num_threads(threads)
    data = transitions(20_000)
    steps = {"plain_torch_sac_updates_per_s": plain_sac_step_fn(data),
             "plain_torch_sac_fused_adam_updates_per_s": plain_sac_step_fn(data, fused_adam=True)}
    for algo in ("sac", "tqc"):
        with_sample, update_only = torchrl_step_fns(algo, data)
        steps[f"torchrl_{algo}_updates_per_s"] = with_sample
        steps[f"torchrl_{algo}_update_only_per_s"] = update_only
    load_before = os.getloadavg()[0]
    result: dict = {}
    for clock_name, clock in (("wall", time.perf_counter), ("cpu", time.process_time)):
        rates = best_rates(steps, clock)
        rates["torchrl_sac_over_plain"] = rates["torchrl_sac_updates_per_s"] / rates["plain_torch_sac_updates_per_s"]
        rates["torchrl_sac_over_plain_fused_adam"] = (rates["torchrl_sac_updates_per_s"]
                                                      / rates["plain_torch_sac_fused_adam_updates_per_s"])
        rates["torchrl_tqc_over_sac"] = rates["torchrl_tqc_updates_per_s"] / rates["torchrl_sac_updates_per_s"]
        result[clock_name] = rates
    result["target_ratio"] = 0.7
    result["meets_target_wall"] = result["wall"]["torchrl_sac_over_plain"] >= 0.7
    result["meets_target_cpu"] = result["cpu"]["torchrl_sac_over_plain"] >= 0.7
    result["setup"] = {"obs_dim": OBS_DIM, "action_dim": ACTION_DIM, "batch": BATCH, "hidden": list(HIDDEN),
                       "sac_critics": 2, "tqc_critics": 5, "tqc_quantiles": 25, "updates_per_round": UPDATES,
                       "rounds": ROUNDS, "torch_threads": threads, "torch": torch.__version__,
                       "machine": platform.processor() or platform.machine(),
                       "cpus_available": len(os.sched_getaffinity(0)), "load_avg_1min_before": load_before,
                       "load_avg_1min_after": os.getloadavg()[0]}
    result["meta"] = run_record(time.perf_counter() - started)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
