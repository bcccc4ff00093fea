"""How many goal-cloud points fall on the target part? (procedural test set, dev objects)

    python bench/part_coverage.py [--sources procedural partnet] [--seed 0] [--plot-only]

Issue 4 asks for a goal camera whose resolution gives the target part at least 200 points. Each
instance is reset once (its camera drawn with `seed`) and both goal renders are counted twice: the
part's pixels in the render (`AOTEnv.raw_part_points`), and its points in the resampled N-point
cloud that every policy sees (`AOTEnv.cloud_part_mask`: after cropping to the object and uniform
resampling, the part's share of the object's visible surface). The camera frames the part's swept
sphere (`aot_envs.camera.CameraSpec`), so a small part on a large object (a drawer of a tall
cabinet, a switch's toggle) keeps few cloud points however many pixels it has.
Writes results/bench/part_coverage.json and, per task, the cloud counts against 200 as a plot beside it.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import tyro
from tqdm import tqdm

from agents.provenance import run_record
from aot_envs import make_any_part_env
from aot_envs.assets.sources import available_sources

TARGET_POINTS = 200
"""Issue 4's minimum for the target part."""


@dataclass
class Args:
    sources: tuple[str, ...] = ("procedural", "partnet")
    """Which sets to run (`partnet` = the dev objects unless --dataset-dir says otherwise)."""
    dataset_dir: str | None = None
    """PartNet-Mobility folder for `partnet` (default: ../shared/partnet_mobility_dev)."""
    seed: int = 0
    """Reset seed of every instance (it draws the camera)."""
    out: Path = Path("results/bench/part_coverage.json")
    plot_only: bool = False
    """Only re-draw the plot from an existing `--out` JSON (no resets)."""


def _summary(counts: list[int]) -> dict:
    c = np.asarray(counts)
    return dict(median=float(np.median(c)), min=int(c.min()), at_least_target=round(float((c >= TARGET_POINTS).mean()), 3))


def run_source(source: str, args: Args) -> dict:
    env = make_any_part_env(source, args.dataset_dir)
    rows = []
    for inst in tqdm(env.unwrapped.sim_env.instances, desc=source, unit="instance"):
        env.reset(seed=args.seed, options={"object_id": inst.object_id, "joint": inst.joint})
        sim = env.unwrapped.sim_env
        rows.append(dict(key=inst.key, task=inst.task, pixels=[int(n) for n in sim.raw_part_points],
                         cloud_points=[int(m.sum()) for m in sim.cloud_part_mask]))
    env.close()
    # The smaller of the two placements: where the part is seen least (a drawer hides its own front).
    least = {r["key"]: min(r["cloud_points"]) for r in rows}
    tasks = sorted({r["task"] for r in rows})
    per_task = {t: _summary([least[r["key"]] for r in rows if r["task"] == t]) for t in tasks}
    return dict(instances=len(rows), cloud_points=_summary(list(least.values())),
                pixels=_summary([min(r["pixels"]) for r in rows]), per_task=per_task, all=rows)


def render_plot(result: dict, out: Path) -> None:
    """Per task, the part's cloud points (the smaller placement) of every instance, against 200."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = [s for s in ("procedural", "partnet") if s in result]
    fig, axes = plt.subplots(1, len(sources), figsize=(6 + 5 * len(sources), 4.5), squeeze=False,
                             gridspec_kw={"width_ratios": [3] + [1] * (len(sources) - 1)})
    for ax, source in zip(axes[0], sources):
        rows = result[source]["all"]
        tasks = sorted({r["task"] for r in rows})
        data = [[max(1, min(r["cloud_points"])) for r in rows if r["task"] == t] for t in tasks]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(tasks) + 1), tasks, rotation=70, ha="right", fontsize=7)
        ax.set_yscale("log")
        ax.axhline(TARGET_POINTS, color="black", lw=0.7, ls="--", label=f"{TARGET_POINTS} points (issue 4)")
        ax.set_title(f"{source}: {result[source]['cloud_points']['at_least_target']:.0%} of "
                     f"{result[source]['instances']} at >= {TARGET_POINTS}", fontsize=9)
        ax.set_ylabel("part points of the goal cloud")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(args: Args) -> None:
    if args.plot_only:
        render_plot(json.loads(args.out.read_text()), args.out.with_suffix(".png"))
        return
    t0 = time.perf_counter()
    out = dict(config={**asdict(args), "out": str(args.out)})
    for source in available_sources(args.sources, args.dataset_dir):
        out[source] = run_source(source, args)
        s = out[source]
        print(f"{source}: the part's cloud points (smaller placement) median {s['cloud_points']['median']:.0f}, "
              f"min {s['cloud_points']['min']}, {s['cloud_points']['at_least_target']:.0%} of {s['instances']} "
              f"at >= {TARGET_POINTS}; render pixels median {s['pixels']['median']:.0f}, min {s['pixels']['min']}")
        for task, t in s["per_task"].items():
            print(f"  {task:24s} median {t['median']:6.0f}  min {t['min']:5d}  >= {TARGET_POINTS}: {t['at_least_target']:.0%}")
    out["meta"] = run_record(time.perf_counter() - t0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    render_plot(out, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main(tyro.cli(Args))
