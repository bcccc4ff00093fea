"""One task instance: an (object, joint) pair on disk, in the PartNet-Mobility layout.

The procedural set and the real dataset share this record and the one index reader
(`aot_envs.assets.partnet_mobility.index_dataset`), so every later stage has one code path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Instance:
    object_id: str
    """Folder name of the object (PartNet-Mobility anno id, or `proc_<category>_<seed>`)."""
    urdf: Path
    """Absolute path of `<object>/mobility.urdf`."""
    category: str
    """`model_cat` from `meta.json`."""
    task: str
    """Task name from `aot_envs.tasks` (`OpenAnyPart` for categories outside the 17 tasks)."""
    joint: str
    """URDF name of the target joint."""
    link: str
    """URDF name of the joint's child link (the moving part)."""
    joint_kind: str
    """`revolute` or `prismatic` (continuous joints are revolute)."""
    semantic: str | None
    """The link's label from `semantics.txt` (e.g. `rotation_door`), or None if that file is missing."""
    lower: float
    """Joint lower limit in URDF units (radians, or URDF metres before `scale`)."""
    upper: float
    """Joint upper limit, as `lower`. Continuous joints get a finite range (see the index reader)."""
    scale: float
    """Uniform factor that takes the URDF's geometry to the category's real-world size."""

    @property
    def key(self) -> str:
        """Stable id of the instance: `<object_id>:<joint>`."""
        return f"{self.object_id}:{self.joint}"
