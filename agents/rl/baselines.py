"""Train (or continue) the six baselines, SAC and TQC x raw, raw_jp, aot, then export and plot them.

    python -m agents.rl.baselines --steps 100000 --seed 0            # all six, one after another
    python -m agents.rl.baselines --algos tqc --obs raw_jp --steps 20000

Each configuration lives in `runs/{algo}__{obs}__{seed}__{time}/`; a later call finds that folder
and resumes it up to the new `--steps` (checkpoints are atomic, so a killed sweep loses at most
`log.checkpoint_every` steps). Finished runs are exported for the evaluator to
`results/checkpoints/rl/{algo}__{obs}.pt` and plotted to `results/rl/<run>.png`. The budget a run
had is in its checkpoint (`frames`, `updates`) and log, so the table can say how trained a row is.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import tyro

from agents.rl.config import ALGOS, OBS_MODES, TrainConfig

REPO = Path(__file__).resolve().parents[2]
EXPORT_DIR = REPO / "results" / "checkpoints" / "rl"
PLOT_DIR = REPO / "results" / "rl"


@dataclass
class SweepConfig:
    steps: int = 100_000
    """Env steps per configuration (the documented budget: see docs/rl.md)."""
    seed: int = 0
    algos: tuple[str, ...] = ALGOS
    obs: tuple[str, ...] = OBS_MODES
    base: TrainConfig = field(default_factory=TrainConfig)
    """Everything else of each run (`--base.env.num-workers 2`, ...)."""
    export_dir: Path = EXPORT_DIR
    """Where the evaluator's `{algo}__{obs}.pt` policies go."""
    plot_dir: Path = PLOT_DIR
    """Where the learning curves `<run>.png` go."""


def existing_run(root: Path, algo: str, obs: str, seed: int) -> Path | None:
    """The newest run folder of this configuration that has a checkpoint."""
    runs = sorted(p for p in root.glob(f"{algo}__{obs}__{seed}__*") if (p / "checkpoint.pt").is_file())
    return runs[-1] if runs else None


def plot_learning_curve(run_dir: Path, out: Path) -> Path:
    """Success rate (train and held-out eval) and episode return against env steps, from the run's
    `log.jsonl`: the return shows learning while success is still rare."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.rl.run_log import read_log

    records = read_log(run_dir)
    fig, (ax, ax_ret) = plt.subplots(1, 2, figsize=(9, 3.2))
    for key, label in (("train/success", "train (exploring)"), ("eval/success_rate", "eval (held-out)")):
        pts = [(r["step"], r[key]) for r in records if key in r]
        if pts:
            ax.plot(*zip(*pts), marker="." if key.startswith("eval") else None, label=label)
    ax.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02), title=run_dir.name)
    ax.legend(loc="upper left")
    for key, label in (("train/episode_reward", "train (exploring)"), ("eval/return", "eval (held-out)")):
        pts = [(r["step"], r[key]) for r in records if key in r]
        if pts:
            ax_ret.plot(*zip(*pts), marker="." if key.startswith("eval") else None, label=label)
    ax_ret.set(xlabel="env steps", ylabel="episode return (dense reward)", title="return")
    ax_ret.legend(loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main(sweep: SweepConfig) -> None:
    import train_rl
    from agents.rl.policy import export_policy

    root = Path(sweep.base.log.root)
    for algo in sweep.algos:
        for obs in sweep.obs:
            run = existing_run(root, algo, obs, sweep.seed)
            cfg = dataclasses.replace(sweep.base, algo=algo, obs=obs, steps=sweep.steps, seed=sweep.seed,
                                      resume=str(run) if run is not None else None)
            try:
                train_rl.main(cfg)
            except SystemExit as done:  # already trained to --steps: just export and plot
                print(done)
            run = existing_run(root, algo, obs, sweep.seed)
            if run is not None:
                export_policy(run, sweep.export_dir / f"{algo}__{obs}.pt")
                plot_learning_curve(run, sweep.plot_dir / f"{run.name}.png")


if __name__ == "__main__":
    main(tyro.cli(SweepConfig))
