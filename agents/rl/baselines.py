"""Train (or continue) the six baselines, SAC and TQC x raw, raw_jp, aot, then export and plot them.

    python -m agents.rl.baselines --steps 100000 --seed 0            # all six, one after another
    python -m agents.rl.baselines --algos tqc --obs raw_jp --steps 20000
    python -m agents.rl.baselines --publish-only                     # export + plot what exists

Each configuration lives in `runs/{algo}__{obs}__{seed}__{time}/`; a later call finds that folder
and resumes it up to the new `--steps` (checkpoints are atomic, so a killed sweep loses at most
`log.checkpoint_every` steps). Finished runs are exported for the evaluator to
`results/checkpoints/rl/{algo}__{obs}.pt` and plotted to `results/rl/<run>.png`. The budget a run
had is in its checkpoint (`frames`, `updates`) and log, so the table can say how trained a row is.
"""

from __future__ import annotations

import dataclasses
import shutil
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
    """Where the learning curves `<run>.png`, the runs' logs `<run>.jsonl` and `summary.png` go."""
    publish_only: bool = False
    """Train nothing: export, copy the logs and plot the existing runs (e.g. after killing a sweep)."""


def existing_run(root: Path, algo: str, obs: str, seed: int) -> Path | None:
    """The newest run folder of this configuration that has a checkpoint."""
    runs = sorted(p for p in root.glob(f"{algo}__{obs}__{seed}__*") if (p / "checkpoint.pt").is_file())
    return runs[-1] if runs else None


def _plot_series(ax, records: list[dict], key: str, label: str) -> None:
    """One log key against env steps (points for the sparse evaluations), if the log has it."""
    pts = [(r["step"], r[key]) for r in records if key in r]
    if pts:
        ax.plot(*zip(*pts), marker="." if key.startswith("eval") else None, label=label)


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
        _plot_series(ax, records, key, label)
    ax.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02), title=run_dir.name)
    ax.legend(loc="upper left")
    for key, label in (("train/episode_reward", "train (exploring)"), ("eval/return", "eval (held-out)")):
        _plot_series(ax_ret, records, key, label)
    ax_ret.set(xlabel="env steps", ylabel="episode return (dense reward)", title="return")
    ax_ret.legend(loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_summary(logs: dict[str, Path], out: Path) -> Path:
    """One panel per metric, one line per configuration: held-out eval return and the exploring
    policy's episode return against env steps, from the runs' logs (`{config: log.jsonl}`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.rl.run_log import log_records

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, log in sorted(logs.items()):
        records = log_records(log)
        for ax, key in zip(axes, ("eval/return", "train/episode_reward")):
            _plot_series(ax, records, key, name)
    axes[0].set(xlabel="env steps", ylabel="return", title="held-out eval (deterministic)")
    axes[1].set(xlabel="env steps", ylabel="return", title="training episodes (exploring)")
    axes[1].legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def publish(run: Path, algo: str, obs: str, sweep: SweepConfig) -> Path:
    """Export the run's policy for the evaluator, keep a copy of its log beside its plot, plot it."""
    from agents.rl.policy import export_policy
    from agents.rl.run_log import LOG_FILE

    export_policy(run, sweep.export_dir / f"{algo}__{obs}.pt")
    log = sweep.plot_dir / f"{run.name}.jsonl"
    log.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run / LOG_FILE, log)
    plot_learning_curve(run, sweep.plot_dir / f"{run.name}.png")
    return log


def main(sweep: SweepConfig) -> None:
    import train_rl

    root = Path(sweep.base.log.root)
    logs = {}
    for algo in sweep.algos:
        for obs in sweep.obs:
            run = existing_run(root, algo, obs, sweep.seed)
            if not sweep.publish_only:
                cfg = dataclasses.replace(sweep.base, algo=algo, obs=obs, steps=sweep.steps, seed=sweep.seed,
                                          resume=str(run) if run is not None else None)
                try:
                    train_rl.main(cfg)
                except SystemExit as done:  # already trained to --steps: just export and plot
                    print(done)
                run = existing_run(root, algo, obs, sweep.seed)
            if run is not None:
                logs[f"{algo}/{obs}"] = publish(run, algo, obs, sweep)
    # Every published run's curve, including those of other sweeps (one per configuration).
    for log in sweep.plot_dir.glob("*__*__*__*.jsonl"):
        algo, obs = log.name.split("__")[:2]
        logs.setdefault(f"{algo}/{obs}", log)
    if logs:
        plot_summary(logs, sweep.plot_dir / "summary.png")


if __name__ == "__main__":
    main(tyro.cli(SweepConfig))
