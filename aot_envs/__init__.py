"""The AOT Gymnasium suite: one id per task of `aot_envs.tasks`, plus `AOT/OpenAnyPart-v0`.

    import gymnasium as gym, aot_envs
    env = gym.make("AOT/OpenDoor-v0", obs_mode="raw", asset_source="procedural")

Ids are registered with gymnasium directly (not through ManiSkill's `register_env`, which would stack
a second TimeLimit), with the string entry point `aot_envs.wrappers:make_env`, generated from the
task table. `aot_envs.make` does the same as `gym.make` but first checks the id and lists the valid
ones when it is unknown (gymnasium itself only suggests the closest).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from aot_envs.tasks import ALL_TASKS

EPISODE_STEPS = 250
"""Fixed episode length in control steps (20 Hz control: 12.5 s of simulated time)."""
ENTRY_POINT = "aot_envs.wrappers:make_env"


def env_ids() -> list[str]:
    """Every registered id, in task-table order."""
    return [t.env_id for t in ALL_TASKS]


def _register_all() -> None:
    for task in ALL_TASKS:
        if task.env_id not in gym.registry:
            gym.register(id=task.env_id, entry_point=ENTRY_POINT, kwargs={"task": task.name},
                         max_episode_steps=EPISODE_STEPS)


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """`gym.make` for AOT ids, with an error that lists the valid ids."""
    if env_id not in env_ids():
        raise gym.error.NameNotFound(f"unknown AOT env id {env_id!r}; valid ids: {', '.join(env_ids())}")
    return gym.make(env_id, **kwargs)


def make_any_part_env(asset_source: str, dataset_dir: str | None = None, obs_mode: str = "raw") -> gym.Env:
    """`AOT/OpenAnyPart-v0` over every instance of `asset_source`, for the scripts that visit them
    all; `partnet` defaults to the dev objects (`DEV_DATASET_DIR`)."""
    from aot_envs.assets.sources import DEV_DATASET_DIR

    kwargs: dict[str, Any] = dict(asset_source=asset_source, obs_mode=obs_mode)
    if asset_source == "partnet":
        kwargs["dataset_dir"] = dataset_dir or str(DEV_DATASET_DIR)
    return gym.make("AOT/OpenAnyPart-v0", **kwargs)


_register_all()
