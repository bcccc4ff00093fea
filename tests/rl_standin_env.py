"""A small stand-in for the AOT suite's Gymnasium env, for the RL tests only (not in the package).

It has the same kind of Dict observation as `AOT/<Task>-v0`: the agent's own state (TCP pose,
velocity, gripper opening, contact) plus, per `obs_mode`, the two goal clouds (`raw`), the joint
spec and part pose (`raw_jp`) or an AOT vector (`aot`). The "joint" is a scalar that moves when
the action pushes along a hidden per-episode direction; success is the joint past 80% of its range.

Registered as `AOTStandIn/OpenThing-v0`. Use it by id from anywhere with
`gym.make("rl_standin_env:AOTStandIn/OpenThing-v0")` when `tests/` is on `sys.path`
(Gymnasium imports the module named before the colon).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ENV_ID = "AOTStandIn/OpenThing-v0"
NUM_POINTS = 2048
ACTION_DIM = 7
MAX_STEPS = 25


class StandInOpenEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, obs_mode: str = "raw", asset_source: str = "procedural", split: str = "train",
                 num_points: int = NUM_POINTS):
        if obs_mode not in ("raw", "raw_jp", "aot"):
            raise ValueError(f"unknown obs_mode {obs_mode!r}; use raw, raw_jp or aot")
        self.obs_mode, self.split, self.num_points = obs_mode, split, num_points
        box = lambda *shape: spaces.Box(-np.inf, np.inf, shape, np.float32)  # noqa: E731
        obs = {
            "tcp_pose": box(7),
            "tcp_vel": box(6),
            "gripper_opening": spaces.Box(0.0, 1.0, (1,), np.float32),
            "contact": spaces.Box(0.0, 1.0, (1,), np.float32),
        }
        if obs_mode in ("raw", "raw_jp"):
            obs["cloud_initial"] = box(num_points, 3)
            obs["cloud_final"] = box(num_points, 3)
        if obs_mode == "raw_jp":
            obs["joint_spec"] = box(8)
            obs["part_pose"] = box(7)
        if obs_mode == "aot":
            obs["aot"] = box(32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        pose = np.zeros(7, np.float32)
        pose[:3] = self._tcp
        pose[3] = 1.0
        obs = {
            "tcp_pose": pose,
            "tcp_vel": np.concatenate([self._vel, np.zeros(3, np.float32)]).astype(np.float32),
            "gripper_opening": np.array([0.5], np.float32),
            "contact": np.array([float(self._q > 0)], np.float32),
        }
        if "cloud_initial" in self.observation_space.spaces:
            obs["cloud_initial"], obs["cloud_final"] = self._clouds
        if self.obs_mode == "raw_jp":
            obs["joint_spec"] = np.concatenate([self._dir, np.zeros(3), [0.0, 1.0]]).astype(np.float32)
            obs["part_pose"] = np.array([self._q, 0, 0, 1, 0, 0, 0], np.float32)
        if self.obs_mode == "aot":
            obs["aot"] = np.concatenate([self._dir, np.zeros(29)]).astype(np.float32)
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        d = rng.normal(size=3)
        self._dir = (d / np.linalg.norm(d)).astype(np.float32)
        self._tcp = np.zeros(3, np.float32)
        self._vel = np.zeros(3, np.float32)
        self._q = 0.0
        base = rng.uniform(-0.5, 0.5, (self.num_points, 3)).astype(np.float32)
        # The final cloud is the initial one moved along the hidden direction: a static goal pair.
        self._clouds = (base, base + 0.3 * self._dir)
        return self._obs(), {"success": False}

    def step(self, action):
        action = np.asarray(action, np.float32)
        if not np.all(np.isfinite(action)):
            raise ValueError("action contains NaN or inf")
        self._vel = 0.05 * np.clip(action[:3], -1, 1)
        self._tcp = self._tcp + self._vel
        progress = float(self._vel @ self._dir) / 0.05
        self._q = float(np.clip(self._q + 0.1 * progress, 0.0, 1.0))
        success = self._q >= 0.8
        reward = float(progress) + 5.0 * success
        return self._obs(), reward, bool(success), False, {"success": bool(success)}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point="rl_standin_env:StandInOpenEnv", max_episode_steps=MAX_STEPS)
