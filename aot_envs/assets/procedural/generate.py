"""Public API of the procedural set: one object from a seed, or a whole split, cached on disk.

Splits are seed ranges that never overlap: `train` uses seeds `TRAIN_SEED0 + k`, `test` uses
`TEST_SEED0 + k`, per category. The cache lives in
`$AOT_CACHE_DIR/procedural/v<GENERATOR_VERSION>/<split>-<n_per_category>/` (default
`AOT_CACHE_DIR=~/.cache/aot_suite`); bump `GENERATOR_VERSION` whenever the output changes, so
a new version regenerates into a new folder. A split is written to a temporary folder and renamed
into place, so two processes never see a half-written split and a split folder that exists is
complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zlib
from pathlib import Path

import numpy as np

from ...tasks import CATEGORIES
from .categories import GENERATORS
from .urdf import write_object

GENERATOR_VERSION = 4
SPLITS = ("train", "test")
TRAIN_SEED0 = 0
TEST_SEED0 = 100_000
DEFAULT_N_PER_CATEGORY = {"train": 100, "test": 24}
"""Objects per category. 24 test objects give every one of the 17 tasks >= 20 test instances:
categories with two tasks (StorageFurniture, Table) yield several doors or drawers per object."""


def object_id(category: str, seed: int) -> str:
    return f"proc_{category}_{seed}"


def split_seeds(split: str, n_per_category: int) -> range:
    """The seeds of a split (the same range for every category)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid splits: {', '.join(SPLITS)}")
    seed0 = TRAIN_SEED0 if split == "train" else TEST_SEED0
    return range(seed0, seed0 + n_per_category)


def _rng(category: str, seed: int) -> np.random.Generator:
    # The category enters the stream so that seed k of two categories draws different numbers.
    return np.random.default_rng([zlib.crc32(category.encode()), seed])


def generate_object(category: str, seed: int, out_dir: Path) -> Path:
    """Write object `proc_<category>_<seed>` under `out_dir` and return its folder."""
    if category not in GENERATORS:
        raise ValueError(f"no procedural generator for category {category!r}; valid: {', '.join(CATEGORIES)}")
    model = GENERATORS[category](_rng(category, seed), seed)
    return write_object(model, Path(out_dir), object_id(category, seed),
                        meta_extra={"generator_version": GENERATOR_VERSION})


def cache_root() -> Path:
    return Path(os.environ.get("AOT_CACHE_DIR", Path.home() / ".cache" / "aot_suite")).expanduser()


def generate_split(split: str, out_dir: Path | None = None, n_per_category: int | None = None) -> Path:
    """The folder holding the `<id>/` objects of `split`, generating it if it is not there yet.

    `out_dir`: where to put the split (default: the cache, see the module docstring); the split
    goes to `<out_dir>/v<GENERATOR_VERSION>/<split>-<n>/` there too, so a new generator version
    never reuses an old copy.
    `n_per_category`: objects per category (default `DEFAULT_N_PER_CATEGORY[split]`).
    """
    split_seeds(split, 0)  # validates the split's name
    n = DEFAULT_N_PER_CATEGORY[split] if n_per_category is None else int(n_per_category)
    if n < 1:
        raise ValueError(f"n_per_category must be >= 1, got {n_per_category}")
    base = (Path(out_dir) if out_dir is not None else cache_root() / "procedural") / f"v{GENERATOR_VERSION}"
    target = base / f"{split}-{n}"
    if target.is_dir():  # only ever created complete, by the rename below
        return target
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{split}-{n}-", dir=base))
    try:
        for category in CATEGORIES:
            for seed in split_seeds(split, n):
                generate_object(category, seed, tmp)
        try:
            tmp.rename(target)
        except OSError:
            # Another process renamed its finished copy first: use that one.
            if not target.is_dir():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target
