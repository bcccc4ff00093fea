"""The single-env, numpy-facing gymnasium environment that `gym.make("AOT/...")` returns.

`AOTGymEnv` owns one `aot_envs.env.AOTEnv` (ManiSkill, `physx_cpu`, `num_envs=1`) and gives the
standard gymnasium API: unbatched float32 numpy observations inside finite `Dict`/`Box` spaces, a
Python float reward, Python bools and a `info` of Python scalars and strings. It is a `gym.Env`
(not a `gym.Wrapper`), so `env.unwrapped` is itself and passes `gymnasium.utils.env_checker`; the
ManiSkill env is `env.unwrapped.sim_env`.

Actions: a (7,) float32 vector in [-1, 1]: TCP translation (x, y, z; 1 = 0.1 m, world frame), TCP
rotation (axis-angle, 1 = 0.1 rad, world axes; ManiSkill's controller negates it, see
`agents.controller`), gripper (-1 closed, 1 open). NaN/inf or wrong-shape actions raise
`ValueError`; finite out-of-range actions are clipped to [-1, 1] (the rotation part is then also
scaled to unit norm by ManiSkill's controller).
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from aot_envs.camera import CameraSpec
from aot_envs.env import AOTEnv
from aot_envs.observations import aot_vector_layout, check_obs_mode, clip_to_space, observation_space

INFO_KEYS = ("success", "open_fraction", "object_id", "joint", "category", "opened", "controlled", "elapsed_steps")


class AOTGymEnv(gym.Env):
    """One AOT task as a plain gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        obs_mode: str = "raw",
        asset_source: str = "procedural",
        dataset_dir: str | None = None,
        split: str = "test",
        num_points: int = 2048,
        camera: CameraSpec = CameraSpec(),
        render_mode: str | None = None,
        **sim_kwargs: Any,
    ):
        check_obs_mode(obs_mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.obs_mode = obs_mode
        self.sim_env = AOTEnv(
            task=task, obs_mode=obs_mode, asset_source=asset_source, dataset_dir=dataset_dir, split=split,
            num_points=num_points, camera=camera, num_envs=1, sim_backend="physx_cpu",
            render_mode=render_mode, **sim_kwargs,
        )
        aot_dim = aot_vector_layout().dim if obs_mode in ("aot_gt", "aot") else None
        self.observation_space = observation_space(obs_mode, num_points, aot_dim)
        self._fixed_obs: dict[str, np.ndarray] = {}  # filled at reset (`_obs`)
        self._dynamic_keys = tuple(self.observation_space.spaces)  # the rest, clipped every step
        space = self.sim_env.single_action_space
        self.action_space = gym.spaces.Box(space.low.astype(np.float32), space.high.astype(np.float32), dtype=np.float32)

    # ------------------------------------------------------------------------------------------ #
    def _obs(self, obs: dict, episode_start: bool = False) -> dict[str, np.ndarray]:
        """Unbatched numpy observation inside the space. The entries fixed for an episode (goal
        clouds, joint spec, AOT vector) are clipped once at reset and copied after that: clipping the
        two (N, 3) clouds every step was a tenth of the step time."""
        keys = self.observation_space.spaces
        if episode_start:
            fixed = set(self.sim_env.episode_obs_keys())
            static = [k for k in keys if k in fixed]
            self._fixed_obs = clip_to_space({k: obs[k][0].cpu().numpy() for k in static}, self.observation_space, static)
            self._dynamic_keys = tuple(k for k in keys if k not in fixed)
        out = clip_to_space({k: obs[k][0].cpu().numpy() for k in self._dynamic_keys}, self.observation_space,
                            self._dynamic_keys)
        return {k: out[k] if k in out else self._fixed_obs[k].copy() for k in keys}

    def _info(self, info: dict) -> dict[str, Any]:
        inst = self.sim_env.instance
        out = {
            "success": bool(info["success"][0]),
            "open_fraction": float(info["open_fraction"][0]),
            "opened": bool(info["opened"][0]),
            "controlled": bool(info["controlled"][0]),
            "elapsed_steps": int(info["elapsed_steps"][0]) if np.ndim(info["elapsed_steps"]) else int(info["elapsed_steps"]),
            "object_id": inst.object_id,
            "joint": inst.joint,
            "category": inst.category,
            "cloud_valid": bool(self.sim_env.cloud_valid.all()),
        }
        return out

    def validate_action(self, action) -> np.ndarray:
        """(7,) float32 clipped into the action space; NaN/inf or a wrong shape raise ValueError."""
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action has shape {a.shape}; expected {self.action_space.shape} (see aot_envs.wrappers)")
        if not np.isfinite(a).all():
            raise ValueError(f"action has NaN or inf entries: {a}; send finite values in [-1, 1]")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # ManiSkill never seeds gymnasium's np_random
        obs, info = self.sim_env.reset(seed=seed, options=options)
        return self._obs(obs, episode_start=True), self._info(info)

    def step(self, action):
        action = self.validate_action(action)
        with warnings.catch_warnings():
            # ManiSkill 3.0.1 calls np.isnan on a torch tensor in BaseAgent.set_action (numpy 2 deprecation).
            warnings.filterwarnings("ignore", message=r"__array_wrap__ must accept context", category=DeprecationWarning)
            obs, reward, terminated, truncated, info = self.sim_env.step(action)
        return self._obs(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info(info)

    def render(self):
        if self.render_mode == "rgb_array":
            return self.sim_env.render()[0].cpu().numpy()
        return None

    def close(self):
        self.sim_env.close()


def make_env(task: str, **kwargs: Any) -> AOTGymEnv:
    """Entry point of every registered `AOT/<Name>-v0` id (gymnasium adds the TimeLimit)."""
    return AOTGymEnv(task=task, **kwargs)
