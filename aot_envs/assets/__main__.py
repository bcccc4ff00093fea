"""Command line for the suite's assets.

    python -m aot_envs.assets list --dataset-dir DIR     # index a PartNet-Mobility-layout folder
    python -m aot_envs.assets list --source procedural   # index the procedural test split
    python -m aot_envs.assets generate --split test      # write the procedural set, print where

`list` prints the instances per task, the counts per category, and every problem the index met
(skipped objects with their reasons, then notes). `--json PATH` also writes all of it as JSON.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Literal, Union

import tyro

from aot_envs.assets.partnet_mobility import DatasetError, DatasetIndex
from aot_envs.assets.sources import index_source
from aot_envs.tasks import ALL_TASKS


@dataclass
class List:
    """Index a dataset folder and print tasks, counts per category and skipped problems."""

    dataset_dir: Path | None = None
    """Folder of object folders; default: $PARTNET_MOBILITY_DIR or ManiSkill's partnet_mobility/dataset
    (for --source partnet), or the procedural cache (for --source procedural)."""
    source: Literal["partnet", "procedural"] = "partnet"
    """Which source to index."""
    split: str = "test"
    """partnet: test (all), train or val; procedural: train or test."""
    json: Path | None = None
    """Also write the index (instances and problems) to this JSON file."""


@dataclass
class Generate:
    """Write the procedural set (cached; regenerated when the generator changes) and print where."""

    split: Literal["train", "test", "both"] = "both"
    """Which split to write."""
    out_dir: Path | None = None
    """Where to write it; default: the generator's cache folder."""


def format_index(index: DatasetIndex) -> str:
    """The human-readable report of `list`."""
    lines = [f"{index.root}: {index.n_objects} objects, {len(index.instances)} (object, joint) instances"]
    by_task = Counter(i.task for i in index.instances)
    lines.append("\nTasks (instances / objects):")
    for task in ALL_TASKS:
        objects = {i.object_id for i in index.instances if i.task == task.name}
        lines.append(f"  {task.name:24s} {by_task.get(task.name, 0):5d} / {len(objects):d}")
    lines.append("\nCategories (objects / instances):")
    categories = sorted({i.category for i in index.instances})
    for category in categories:
        objects = {i.object_id for i in index.instances if i.category == category}
        n = sum(i.category == category for i in index.instances)
        lines.append(f"  {category:24s} {len(objects):5d} / {n:d}")
    skipped = [p for p in index.problems if p.skipped]
    notes = [p for p in index.problems if not p.skipped]
    lines.append(f"\nSkipped objects ({len(skipped)}):")
    lines += [f"  {p.object_id}: {p.reason}" for p in skipped] or ["  none"]
    lines.append(f"\nNotes ({len(notes)}):")
    lines += [f"  {p.object_id}: {p.reason}" for p in notes] or ["  none"]
    return "\n".join(lines)


def run_list(args: List) -> int:
    try:
        index = index_source(args.source, args.split, args.dataset_dir)
    except (DatasetError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_index(index))
    if args.json is not None:
        payload = {
            "root": str(index.root),
            "n_objects": index.n_objects,
            "instances": [{**asdict(i), "urdf": str(i.urdf)} for i in index.instances],
            "problems": [asdict(p) for p in index.problems],
        }
        args.json.write_text(json.dumps(payload, indent=1) + "\n")
        print(f"\nwrote {args.json}")
    return 0


def run_generate(args: Generate) -> int:
    from aot_envs.assets.procedural import generate_split

    for split in ("train", "test") if args.split == "both" else (args.split,):
        folder = Path(generate_split(split, out_dir=args.out_dir))
        n = sum(1 for p in folder.iterdir() if (p / "mobility.urdf").is_file())
        print(f"{split}: {n} objects in {folder}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(
        Union[Annotated[List, tyro.conf.subcommand("list")], Annotated[Generate, tyro.conf.subcommand("generate")]],
        args=argv,
    )
    return run_list(args) if isinstance(args, List) else run_generate(args)


if __name__ == "__main__":  # guarded: the generator may spawn subprocesses (coacd)
    sys.exit(main())
