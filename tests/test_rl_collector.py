"""torchrl's multi-process collector with 2 CPU workers on the stand-in env, through `make_collector`."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from agents.rl.config import CollectorConfig, EnvConfig, NetworkConfig, TrainConfig
from agents.rl.factories import make_actor_critic, make_collector, make_env

STANDIN = "rl_standin_env:AOTStandIn/OpenThing-v0"


@pytest.fixture
def standin_on_path(monkeypatch):
    # Worker processes import the stand-in env by module name: put tests/ on their path too.
    tests_dir = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([tests_dir, os.environ.get("PYTHONPATH", "")]))
    monkeypatch.syspath_prepend(tests_dir)


def test_multisync_collector_two_workers_collects_and_syncs_weights(standin_on_path):
    torch.set_num_threads(1)
    cfg = TrainConfig(algo="sac", obs="raw_jp", steps=200, env=EnvConfig(env_id=STANDIN, num_workers=2),
                      network=NetworkConfig(hidden=(32,), vector_hidden=(32,)),
                      collector=CollectorConfig(frames_per_batch=40, init_random_frames=0))
    actor, _ = make_actor_critic(cfg, make_env(cfg))
    collector = make_collector(cfg, actor)
    try:
        it = iter(collector)
        first = next(it)
        assert first.numel() == 40
        assert ("next", "success") in first.keys(True) and "joint_spec" in first.keys()
        # Two workers with their own seeds: their action streams differ.
        per_worker = first.reshape(2, -1) if first.ndim == 1 else first
        assert not torch.allclose(per_worker[0]["action"], per_worker[1]["action"])
        # New weights in the trainer's actor must reach the workers: make the policy saturate at +1.
        head = actor.module[0].module.head[-1]
        with torch.no_grad():
            head.weight.zero_()
            head.bias.copy_(torch.cat([torch.full((7,), 20.0), torch.full((7,), -20.0)]))
        collector.update_policy_weights_()
        # A worker may have started its next batch before the update: allow that one batch.
        batches = [next(it), next(it)]
        assert batches[-1]["action"].min() > 0.99
        assert first["action"].min() < 0.5  # ... and the random-init policy did not saturate
    finally:
        collector.shutdown()


def test_serial_envs_per_worker_and_cloud_exclusion(standin_on_path):
    cfg = TrainConfig(algo="tqc", obs="raw_jp", env=EnvConfig(env_id=STANDIN, num_envs=2),
                      network=NetworkConfig(hidden=(16,), vector_hidden=(16,)))
    env = make_env(cfg, seed=0)
    assert tuple(env.batch_size) == (2,)
    # raw_jp networks are MLPs over vectors: the clouds are dropped at the env, never stored.
    assert "cloud_initial" not in env.observation_spec.keys()
    actor, _ = make_actor_critic(cfg, env)
    rollout = env.rollout(3, actor)
    assert rollout.batch_size == (2, 3) and rollout["action"].abs().max() <= 1.0
    raw = make_env(TrainConfig(obs="raw", env=EnvConfig(env_id=STANDIN)))
    assert {"cloud_initial", "cloud_final"} <= set(raw.observation_spec.keys())
