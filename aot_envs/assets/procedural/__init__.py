"""Procedurally generated articulated objects in the PartNet-Mobility layout (no dataset needed).

    from aot_envs.assets.procedural import generate_split, generate_object
    folder = generate_split("test")        # <cache>/procedural/v<N>/test-24/<id>/mobility.urdf ...

Conventions of the generated objects: metres, z-up, resting on z = 0, front (handles) facing -x.
This package must never import `aot_core` (the test objects must not be built from the templates
AOTNet uses to recognise them) nor sapien.
"""

from .categories import GENERATORS
from .generate import (DEFAULT_N_PER_CATEGORY, GENERATOR_VERSION, SPLITS, TEST_SEED0, TRAIN_SEED0,
                       generate_object, generate_split, object_id, split_seeds)
from .parts import HANDLE_STYLES

__all__ = [
    "DEFAULT_N_PER_CATEGORY", "GENERATORS", "GENERATOR_VERSION", "HANDLE_STYLES", "SPLITS", "TEST_SEED0",
    "TRAIN_SEED0", "generate_object", "generate_split", "object_id", "split_seeds",
]
