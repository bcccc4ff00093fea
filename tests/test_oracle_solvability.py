"""Meta-World-style solvability: the ground-truth oracle opens the tasks' instances.

The default suite runs a fast subset (one procedural instance per task, four dev objects); the full
measurement over every instance is `python bench/oracle_solvability.py` (results/oracle_solvability.json).
"""


import pytest

from aot_envs import make_any_part_env
from agents.oracle import run_episode
from aot_envs.tasks import TASKS
from aot_envs.assets.sources import DEV_DATASET_DIR as DEV

# A drawer, a door, a toggle switch, and a microwave's knob dragged by its face with closed fingers
# (it opens only because a drag is not stopped at the TCP's estimate: `hook_goal_fraction`).
DEV_SUBSET = ("40147:joint_1", "9128:joint_1", "102872:joint_0", "7128:joint_3")


# First instances the oracle does not open yet (see results/oracle_solvability.json), each with why.
# Strict: the test fails once one of them opens, so this list cannot go stale. Empty: the oracle
# opens the first test instance of every task.
KNOWN_FAILURES: dict[str, str] = {}


@pytest.fixture(scope="module")
def procedural_env():
    env = make_any_part_env("procedural")
    yield env
    env.close()


@pytest.fixture(scope="module")
def dev_env():
    if not DEV.is_dir():
        pytest.skip(f"dev objects absent: {DEV}")
    env = make_any_part_env("partnet", str(DEV))
    yield env
    env.close()


@pytest.mark.parametrize("task", [
    pytest.param(t.name, marks=pytest.mark.xfail(strict=True, reason=KNOWN_FAILURES[t.name]))
    if t.name in KNOWN_FAILURES else t.name
    for t in TASKS
])
def test_oracle_opens_a_procedural_instance_of_every_task(procedural_env, task):
    instances = [i for i in procedural_env.unwrapped.sim_env.instances if i.task == task]
    if not instances:
        pytest.fail(f"the procedural test set has no instance of {task}")
    inst = instances[0]
    result = run_episode(procedural_env, seed=0, options={"object_id": inst.object_id, "joint": inst.joint})
    assert result["success"], f"{inst.key}: open fraction {result['open_fraction']:.2f} ({result['grasp_kind']})"


@pytest.mark.dev_data
@pytest.mark.parametrize("key", DEV_SUBSET)
def test_oracle_opens_dev_objects(dev_env, key):
    object_id, joint = key.split(":")
    result = run_episode(dev_env, seed=0, options={"object_id": object_id, "joint": joint})
    assert result["success"], f"{key}: open fraction {result['open_fraction']:.2f} ({result['grasp_kind']})"
    assert result["controlled"]


# Instances a grounding rule fixed, each with the grasp kind that opens it now (the rule's regression test).
FIXED_BY_A_RULE = {
    "proc_WashingMachine_100009:joint_0": "handle",  # a pinch backed off beats a hook (the hook lost the handle)
    "proc_Switch_100012:joint_0": "push",  # a toggle no pinch can turn with leverage is pushed at its end
    "proc_Bucket_100021:joint_0": "hook",  # closed fingers checked closed on both sides: a hook at the handle's end is free
    "proc_Switch_100006:joint_0": "push",  # a push with leverage beats a hub pinch without
    "proc_Safe_100022:joint_0": "handle",  # a top too wide in one piece is searched in a shallower band
    "proc_StorageFurniture_100004:joint_1": "handle",  # obstacles sampled 4 mm apart: the worktop's lip above the handle counts
}


@pytest.mark.parametrize("key", FIXED_BY_A_RULE)
def test_oracle_opens_the_instances_a_grounding_rule_fixed(procedural_env, key):
    object_id, joint = key.split(":")
    result = run_episode(procedural_env, seed=0, options={"object_id": object_id, "joint": joint})
    assert result["grasp_kind"] == FIXED_BY_A_RULE[key]
    assert result["success"], f"{key}: open fraction {result['open_fraction']:.2f} ({result['grasp_kind']})"
