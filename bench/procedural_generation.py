"""How long generating the default procedural test split takes (CI does it on a fresh machine).

    python bench/procedural_generation.py

Prints wall and CPU seconds, the object count and the size on disk, as one JSON line.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from aot_envs.assets.procedural import generate_split


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu = time.perf_counter(), time.process_time()
        folder = generate_split("test", out_dir=Path(tmp))
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        objects = [p for p in folder.iterdir() if (p / "mobility.urdf").is_file()]
        size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    print(json.dumps({"split": "test", "objects": len(objects), "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                      "ms_per_object_cpu": round(1000 * cpu / len(objects), 1), "disk_mb": round(size / 2**20, 1)}))


if __name__ == "__main__":
    main()
