"""One Gymnasium env over several tasks: a task drawn uniformly at every reset.

It holds one env per task, each made on first use (so a short run pays only for the tasks it
draws). Memory grows with the tasks drawn: after a few dozen resets all 17 SAPIEN scenes live in
the process (see docs/rl.md for the measured cost). All tasks must share observation and action
spaces, which the AOT suite guarantees per `obs_mode`; a mismatch is an error naming the task.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym


class UniformMultiTaskEnv(gym.Env):
    """Delegates to the env of a task drawn uniformly (from `self.np_random`) at each reset."""

    def __init__(self, env_ids: Sequence[str], make: Callable[[str], gym.Env]):
        if not env_ids:
            raise ValueError("UniformMultiTaskEnv needs at least one env id")
        self.env_ids = list(env_ids)
        self._make = make
        self._envs: dict[str, gym.Env] = {}
        first = self._env(self.env_ids[0])
        self.observation_space = first.observation_space
        self.action_space = first.action_space
        self.metadata = first.metadata
        self._current = first
        self._current_id = self.env_ids[0]

    def _env(self, env_id: str) -> gym.Env:
        if env_id not in self._envs:
            env = self._make(env_id)
            if self._envs and (env.observation_space != self.observation_space
                               or env.action_space != self.action_space):
                raise ValueError(f"{env_id} has different observation/action spaces than {self.env_ids[0]}; "
                                 "multi-task training needs one shared space per obs_mode")
            self._envs[env_id] = env
        return self._envs[env_id]

    @property
    def current_task(self) -> str:
        return self._current_id

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._current_id = self.env_ids[int(self.np_random.integers(len(self.env_ids)))]
        self._current = self._env(self._current_id)
        # Each task env gets its own seed stream derived from ours, so runs stay reproducible.
        obs, info = self._current.reset(seed=int(self.np_random.integers(2**31)), options=options)
        info = dict(info, task=self._current_id)
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self._current.step(action)
        return obs, reward, terminated, truncated, dict(info, task=self._current_id)

    def close(self):
        for env in self._envs.values():
            env.close()
        self._envs.clear()
