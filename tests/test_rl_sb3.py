"""The Stable-Baselines3 cross-check: SB3's own SAC trains on a suite env unchanged but for dropping
the clouds, saves, and acts through the evaluator's `Agent` interface."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import aot_envs  # noqa: E402,F401  (registers AOT/<Task>-v0)
from agents.rl.sb3_reference import SB3Agent, SB3Config, drop_clouds, train  # noqa: E402


def test_sb3_sac_trains_and_acts_on_the_real_env(tmp_path):
    env = drop_clouds(gym.make("AOT/OpenDoor-v0", obs_mode="raw_jp", split="train"))
    assert not any(len(s.shape) == 2 for s in env.observation_space.spaces.values())
    assert {"joint_axis", "part_pose", "tcp_pose"} <= set(env.observation_space.spaces)
    out = train(SB3Config(steps=48, out=tmp_path / "sb3.zip"), env=env, learning_starts=16, batch_size=8)
    assert out.exists() and out.with_suffix(".json").exists()

    agent = SB3Agent(out)
    obs, info = gym.make("AOT/OpenDoor-v0", obs_mode="raw_jp", split="test").reset(seed=0)
    agent.reset(obs, info)
    action = agent.act(obs, info)
    assert action.shape == (7,) and np.all(np.abs(action) <= 1.0)
    with pytest.raises(KeyError, match="raw_jp"):
        agent.reset({"tcp_pose": obs["tcp_pose"]}, info)
