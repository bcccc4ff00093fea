"""Articulated objects for the suite: the index reader, the sources, and physics-ready loading.

    from aot_envs.assets import list_instances, load_articulation
    instances = list_instances(source="partnet", dataset_dir="~/partnet_mobility", task="OpenDoor")

Importing this package does not import sapien: the loading names (`load_articulation`,
`set_open_fraction`, `open_fraction`, `drive_to_fraction`, `set_drive_fraction`, `release_drive`,
`LoadedObject`, `PhysicsConfig`, `exclude_from_object_collisions`) are looked up from
`aot_envs.assets.loading` on first use.
"""

from __future__ import annotations

from aot_envs.assets.instance import Instance
from aot_envs.assets.partnet_mobility import (
    DatasetError,
    DatasetIndex,
    ObjectError,
    Problem,
    index_dataset,
    index_object,
    resolve_dataset_dir,
)
from aot_envs.assets.sources import SOURCES, index_source, list_instances

_LOADING = ("load_articulation", "set_open_fraction", "open_fraction", "drive_to_fraction", "set_drive_fraction", "release_drive",
            "LoadedObject", "PhysicsConfig", "exclude_from_object_collisions")

__all__ = [
    "DatasetError", "DatasetIndex", "Instance", "ObjectError", "Problem", "SOURCES",
    "index_dataset", "index_object", "index_source", "list_instances", "resolve_dataset_dir", *_LOADING,
]


def __getattr__(name: str):
    if name in _LOADING:
        from aot_envs.assets import loading

        return getattr(loading, name)
    raise AttributeError(f"module 'aot_envs.assets' has no attribute {name!r}")
