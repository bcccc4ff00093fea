"""Benchmark: single-view partial point clouds per second from aot_core, on synthetic AOT instances.

A mixed set of templates, each rendered batched from random cameras; the figure is total clouds
over total wall time (after a warm-up). Writes results/bench/aot_render.json, with the machine's
load and an elementwise-throughput yardstick, since on a shared machine the figure mostly measures
how busy it is.

    python bench/aot_render.py [--batch 128] [--points 2048] [--repeats 3]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import aot_core  # noqa: E402

TEMPLATES = ("cuboid", "cylinder", "ring", "tube", "bar_handle", "ring_handle", "knob", "lever", "panel",
             "drawer", "round_container")


def machine_throughput(n: int = 1 << 22) -> float:
    """Elementwise multiply-adds per second on this machine now: a yardstick for shared CPUs."""
    x = torch.rand(n)
    t0 = time.perf_counter()
    for _ in range(10):
        x = x * 1.0001 + 0.0001
    return 10 * n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=128, help="clouds per template per batch")
    ap.add_argument("--points", type=int, default=2048, help="points per cloud")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes over the template set")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "aot_render.json")
    args = ap.parse_args()

    work = []
    for i, name in enumerate(TEMPLATES):
        t = aot_core.get(name)
        p = t.sample_params(args.batch, seed=i)
        work.append((t, p, aot_core.random_cameras(t, p, seed=i)))
    with torch.no_grad():
        for t, p, cam in work:  # warm-up
            aot_core.render_partial(t, p, args.points, cam, seed=0)
        short = 0
        c0, t0 = time.process_time(), time.perf_counter()
        for r in range(args.repeats):
            for t, p, cam in work:
                _, count = aot_core.render_partial(t, p, args.points, cam, seed=r, return_count=True)
                short += int((count < args.points).sum())
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    clouds = args.repeats * len(work) * args.batch
    yardstick = machine_throughput()
    result = {
        "clouds_per_s": clouds / wall,
        "points_per_cloud": args.points,
        "batch_size": args.batch,
        "clouds": clouds,
        "wall_s": wall,
        "padded_clouds_fraction": short / clouds,
        "templates": list(TEMPLATES),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "process_cpu_s": cpu,
        "load_average_1m": os.getloadavg()[0],
        "elementwise_ops_per_s": yardstick,
        # An extrapolation, not a measurement: the rate scaled to a machine whose yardstick is 1e9
        # elementwise ops/s (a typical idle core); meaningful only when this machine is shared.
        "clouds_per_s_at_1e9_ops_per_s": clouds / wall * 1e9 / yardstick,
        "torch": torch.__version__,
        "command": " ".join([Path(sys.executable).name] + sys.argv),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
