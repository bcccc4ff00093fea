"""The one entry point to task instances: `list_instances(source, split, dataset_dir, task)`.

Two sources, one code path: both are folders in the PartNet-Mobility layout read by the same
index reader (`aot_envs.assets.partnet_mobility.index_dataset`).

- `procedural` (the default, runs anywhere): `aot_envs.assets.procedural.generate_split(split)`
  writes (or reuses from its on-disk cache) the generated objects of `split` (`train` or `test`);
  `dataset_dir`, if given, is where it writes them. They are built at real-world size, so they are
  indexed with scale 1.
- `partnet`: the real PartNet-Mobility dataset, found as `partnet_mobility.resolve_dataset_dir`
  says (`dataset_dir`, else `$PARTNET_MOBILITY_DIR`, else ManiSkill's folder). Splits are those of
  `partnet_mobility.split_of`: `test` is every object; `train` / `val` are disjoint hash halves.
  Each object is scaled to its category's real-world size.

Indexes are cached in memory per (source, split, folder), so environments can call this freely.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from aot_envs.assets.instance import Instance
from aot_envs.assets.partnet_mobility import DatasetIndex, index_dataset, resolve_dataset_dir
from aot_envs.tasks import get_task

SOURCES = ("procedural", "partnet")
PROCEDURAL_SPLITS = ("train", "test")
DEV_DATASET_DIR = Path(os.environ.get("AOT_DEV_DATA", Path(__file__).resolve().parents[3] / "shared" / "partnet_mobility_dev"))
"""The nine real dev objects the benchmarks and tests use: `$AOT_DEV_DATA`, else
`../shared/partnet_mobility_dev` beside this checkout (absent on a fresh machine: they skip)."""


def available_sources(sources: tuple[str, ...], dataset_dir: str | Path | None = None) -> list[str]:
    """`sources` (`procedural`, `partnet`) less `partnet` where its folder (`dataset_dir`, default
    the dev objects) is missing, which it says (the measurement scripts' optional real set)."""
    root = Path(dataset_dir or DEV_DATASET_DIR)
    if "partnet" in sources and not root.is_dir():
        print(f"skipping partnet: {root} not found")
    return [s for s in sources if s != "partnet" or root.is_dir()]


@lru_cache(maxsize=32)
def _cached_index(root: Path, split: str, normalize_scale: bool, stamp: int) -> DatasetIndex:
    # `stamp` (the folder's mtime) re-indexes a folder whose objects were added, removed or
    # regenerated; edits inside an object folder need a new process.
    return index_dataset(root, split=split, normalize_scale=normalize_scale)


def index_source(source: str = "procedural", split: str = "test", dataset_dir: str | Path | None = None) -> DatasetIndex:
    """The full index (instances and problems) of one source and split."""
    if source == "procedural":
        if split not in PROCEDURAL_SPLITS:
            raise ValueError(f"unknown procedural split {split!r}; valid splits: {', '.join(PROCEDURAL_SPLITS)}")
        from aot_envs.assets.procedural import generate_split

        root = Path(generate_split(split, out_dir=dataset_dir)).resolve()
        # A generated folder holds exactly its split: index all of it ("test" = every object).
        return _cached_index(root, "test", False, root.stat().st_mtime_ns)
    if source == "partnet":
        root = resolve_dataset_dir(dataset_dir)
        return _cached_index(root, split, True, root.stat().st_mtime_ns)
    raise ValueError(f"unknown asset source {source!r}; valid sources: {', '.join(SOURCES)}")


def list_instances(
    source: str = "procedural",
    split: str = "test",
    dataset_dir: str | Path | None = None,
    task: str | None = None,
) -> list[Instance]:
    """Task instances of a source and split, optionally of one task.

    `task` is a task name (`OpenCabinetDrawer`, `AOT/OpenCabinetDrawer-v0`, ...); None gives every
    movable joint. `task="OpenAnyPart"` gives the joints that none of the 17 tasks claims (novel
    categories, a microwave's knobs ...). A task with no instance in the source raises ValueError.
    """
    index = index_source(source, split, dataset_dir)
    if task is None:
        return list(index.instances)
    name = get_task(task).name
    found = [i for i in index.instances if i.task == name]
    if not found:
        categories = sorted({i.category for i in index.instances})
        raise ValueError(
            f"{source} split {split!r} at {index.root} has no instance of task {name}; it holds "
            f"{len(index.instances)} instances of categories {', '.join(categories) or 'none'}. "
            "Use a dataset folder with objects of that category, or another task."
        )
    return found
