"""Registration, ids, obs-mode validation and generated docs: no simulator needed."""

import gymnasium as gym
import pytest

import aot_envs
from aot_envs import EPISODE_STEPS, ENTRY_POINT, env_ids
from aot_envs.__main__ import format_list, render_docs, DOCS_PATH
from aot_envs.observations import OBS_MODES
from aot_envs.tasks import ALL_TASKS, TASKS


def test_every_task_is_registered_once_with_a_string_entry_point():
    ids = env_ids()
    assert len(ids) == len(TASKS) + 1 == 18
    assert {"AOT/OpenDoor-v0", "AOT/OpenCabinetDrawer-v0", "AOT/TurnFaucet-v0", "AOT/FlipBucketHandle-v0",
            "AOT/OpenAnyPart-v0"} <= set(ids)
    for task in ALL_TASKS:
        spec = gym.spec(task.env_id)
        assert spec.entry_point == ENTRY_POINT and isinstance(spec.entry_point, str)
        assert spec.kwargs == {"task": task.name}
        assert spec.max_episode_steps == EPISODE_STEPS


def test_unknown_id_lists_the_valid_ones():
    with pytest.raises(gym.error.NameNotFound) as e:
        aot_envs.make("AOT/OpenTheFridge-v0")
    for env_id in env_ids():
        assert env_id in str(e.value)


def test_unknown_obs_mode_lists_the_valid_ones_before_building_anything():
    with pytest.raises(ValueError) as e:
        gym.make("AOT/OpenDoor-v0", obs_mode="pixels")
    for mode in OBS_MODES:
        assert mode in str(e.value)


def test_a_cloud_of_no_points_is_refused_before_building_anything():
    with pytest.raises(ValueError, match="num_points must be >= 1"):
        gym.make("AOT/OpenDoor-v0", num_points=0)


def test_docs_are_generated_from_the_task_table():
    text = render_docs()
    for task in ALL_TASKS:
        assert f"`{task.env_id}`" in text and task.description in text
    assert DOCS_PATH.read_text() == text, "docs/tasks.md is stale: run `python -m aot_envs docs`"


def test_list_prints_every_task_with_its_count():
    from collections import Counter

    out = format_list(Counter({"OpenDoor": 7, "OpenAnyPart": 9}), "procedural", "test")
    lines = out.splitlines()[1:]
    assert len(lines) == len(ALL_TASKS)
    assert any(line.startswith("AOT/OpenDoor-v0") and line.rstrip().endswith(" 7") for line in lines)
    assert any(line.startswith("AOT/OpenBoxLid-v0") and line.rstrip().endswith(" 0") for line in lines)
