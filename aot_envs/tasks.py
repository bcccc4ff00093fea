"""The task table: the suite's 17 (category, moving part) tasks plus the generic OpenAnyPart task.

This is the single place where tasks are defined. Registration (`aot_envs/__init__.py`), the asset
index (which (object, joint) pairs belong to which task), the evaluator and the docs table are all
generated from `TASKS`. Categories follow Where2Act's split.
"""

from __future__ import annotations

from dataclasses import dataclass

# Joint kinds as PartNet-Mobility's URDFs name them (continuous joints count as revolute).
REVOLUTE = "revolute"
PRISMATIC = "prismatic"

# Where2Act's training categories and its five novel ones.
TRAIN_CATEGORIES = (
    "Box", "Door", "Faucet", "Kettle", "Microwave",
    "Refrigerator", "StorageFurniture", "Switch", "TrashCan", "Window",
)
NOVEL_CATEGORIES = ("Bucket", "KitchenPot", "Safe", "Table", "WashingMachine")
CATEGORIES = tuple(sorted(TRAIN_CATEGORIES + NOVEL_CATEGORIES))

# Real-world size of each category: the largest side of the object's axis-aligned bounding box,
# in metres. Procedural bodies are drawn within about ±25% of it (parts such as spouts and handles
# may stick out further); real objects are rescaled to it.
CATEGORY_SIZE_M: dict[str, float] = {
    "Box": 0.35,
    "Bucket": 0.35,
    "Door": 1.6,
    "Faucet": 0.25,
    "Kettle": 0.25,
    "KitchenPot": 0.30,
    "Microwave": 0.50,
    "Refrigerator": 1.50,
    "Safe": 0.50,
    "StorageFurniture": 1.00,
    "Switch": 0.12,
    "Table": 0.90,
    "TrashCan": 0.55,
    "WashingMachine": 0.85,
    "Window": 1.00,
}
# Any category outside the table (Laptop, Dishwasher, ...) is normalized to this size.
DEFAULT_SIZE_M = 0.6


@dataclass(frozen=True)
class TaskSpec:
    """One task: open one kind of movable part on objects of one category."""

    name: str
    """Registered as `AOT/<name>-v0`."""
    category: str | None
    """PartNet-Mobility `model_cat`; None for OpenAnyPart (every category)."""
    joint_kinds: tuple[str, ...]
    """Joint kinds the moving part may have (`revolute`, `prismatic`)."""
    semantics: tuple[str, ...]
    """Substrings of the link's semantic label in `semantics.txt` that select the part; empty = any."""
    description: str
    """One line for the docs table."""

    @property
    def env_id(self) -> str:
        return f"AOT/{self.name}-v0"

    def accepts(self, category: str, joint_kind: str, semantic: str | None) -> bool:
        """Whether an (object, joint) pair belongs to this task.

        `semantic` is the link's label from `semantics.txt`, or None where that file is missing;
        then the joint kind alone decides.
        """
        if self.category is not None and category != self.category:
            return False
        if joint_kind not in self.joint_kinds:
            return False
        if not self.semantics or semantic is None:
            return True
        return any(s in semantic for s in self.semantics)


_R, _P = (REVOLUTE,), (PRISMATIC,)
_RP = (REVOLUTE, PRISMATIC)

TASKS: tuple[TaskSpec, ...] = (
    TaskSpec("OpenBoxLid", "Box", _R, ("lid", "rotation_lid"), "open the hinged lid of a box"),
    TaskSpec("FlipBucketHandle", "Bucket", _R, ("handle",), "flip a bucket's handle up"),
    TaskSpec("OpenDoor", "Door", _R, ("door",), "swing a door open"),
    TaskSpec("TurnFaucet", "Faucet", _R, ("switch", "handle", "lever"), "turn a faucet's handle or switch"),
    TaskSpec("OpenKettleLid", "Kettle", _RP, ("lid",), "open a kettle's lid, hinged or lifted"),
    TaskSpec("LiftKitchenPotLid", "KitchenPot", _P, ("lid",), "lift a kitchen pot's lid"),
    TaskSpec("OpenMicrowaveDoor", "Microwave", _R, ("door",), "open a microwave's door"),
    TaskSpec("OpenRefrigeratorDoor", "Refrigerator", _R, ("door",), "open a refrigerator door"),
    TaskSpec("OpenSafeDoor", "Safe", _R, ("door",), "open a safe's door"),
    TaskSpec("OpenCabinetDoor", "StorageFurniture", _R, ("door",), "open a cabinet door"),
    TaskSpec("OpenCabinetDrawer", "StorageFurniture", _P, ("drawer",), "pull a cabinet drawer out"),
    TaskSpec("ToggleSwitch", "Switch", _RP, ("button", "switch", "lever", "toggle"), "flip or slide a switch"),
    TaskSpec("OpenTableDoor", "Table", _R, ("door",), "open a door in a table's cabinet"),
    TaskSpec("OpenTableDrawer", "Table", _P, ("drawer",), "pull a table's drawer out"),
    TaskSpec("OpenTrashCanLid", "TrashCan", _R, ("lid", "cover"), "open a trash can's lid"),
    TaskSpec("OpenWashingMachineDoor", "WashingMachine", _R, ("door",), "open a washing machine's door"),
    TaskSpec("OpenWindow", "Window", _RP, ("window",), "slide or swing a window open"),
)
assert len(TASKS) == 17

# The generic task: any movable part of any category; used for novel categories.
OPEN_ANY_PART = TaskSpec("OpenAnyPart", None, _RP, (), "open any movable part of any object")

ALL_TASKS: tuple[TaskSpec, ...] = TASKS + (OPEN_ANY_PART,)
_BY_NAME = {t.name: t for t in ALL_TASKS}


def task_names(include_any: bool = False) -> list[str]:
    """Names of the 17 tasks in table order (plus OpenAnyPart if asked)."""
    return [t.name for t in (ALL_TASKS if include_any else TASKS)]


def get_task(name: str) -> TaskSpec:
    """A task by name, with or without the `AOT/` prefix and `-v0` suffix."""
    key = name.removeprefix("AOT/").removesuffix("-v0")
    if key not in _BY_NAME:
        raise KeyError(f"unknown task {name!r}; valid tasks: {', '.join(_BY_NAME)}")
    return _BY_NAME[key]


def task_for(category: str, joint_kind: str, semantic: str | None) -> TaskSpec | None:
    """The first of the 17 tasks an (object, joint) pair belongs to, or None."""
    for t in TASKS:
        if t.accepts(category, joint_kind, semantic):
            return t
    return None


def category_size(category: str) -> float:
    """Real-world largest extent of a category, in metres."""
    return CATEGORY_SIZE_M.get(category, DEFAULT_SIZE_M)
