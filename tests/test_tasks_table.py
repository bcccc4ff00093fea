"""The task table is the one source of the suite's 17 tasks."""

import pytest

from aot_envs import tasks


def test_seventeen_tasks_over_fifteen_categories():
    assert len(tasks.TASKS) == 17
    assert len({t.name for t in tasks.ALL_TASKS}) == 18
    assert {t.category for t in tasks.TASKS} == set(tasks.CATEGORIES)
    assert len(tasks.CATEGORIES) == 15
    assert set(tasks.NOVEL_CATEGORIES) == {"Bucket", "KitchenPot", "Safe", "Table", "WashingMachine"}
    assert set(tasks.CATEGORY_SIZE_M) == set(tasks.CATEGORIES)


def test_assignment_from_real_labels():
    # Labels as they appear in PartNet-Mobility's semantics.txt.
    assert tasks.task_for("StorageFurniture", "revolute", "rotation_door").name == "OpenCabinetDoor"
    assert tasks.task_for("StorageFurniture", "prismatic", "drawer").name == "OpenCabinetDrawer"
    assert tasks.task_for("Bucket", "revolute", "handle").name == "FlipBucketHandle"
    assert tasks.task_for("Switch", "revolute", "toggle_button").name == "ToggleSwitch"
    assert tasks.task_for("KitchenPot", "prismatic", "lid").name == "LiftKitchenPotLid"
    # A microwave's knob is not its door; a laptop is outside the table.
    assert tasks.task_for("Microwave", "revolute", "knob") is None
    assert tasks.task_for("Laptop", "revolute", "screen") is None
    assert tasks.OPEN_ANY_PART.accepts("Laptop", "revolute", "screen")
    # Without semantics.txt the joint kind decides.
    assert tasks.task_for("Table", "prismatic", None).name == "OpenTableDrawer"


def test_lookup_errors_list_valid_names():
    assert tasks.get_task("AOT/OpenDoor-v0").name == "OpenDoor"
    with pytest.raises(KeyError, match="OpenCabinetDrawer"):
        tasks.get_task("OpenDor")
