"""Train a SAC or TQC baseline of the AOT suite (torchrl), cleanrl-style: read it top to bottom.

    python train_rl.py --algo tqc --obs raw_jp --steps 100000 --seed 0
    python train_rl.py --resume runs/tqc__raw_jp__0__1765756800 --steps 200000

Writes `runs/{algo}__{obs}__{seed}__{time}/`: `config.json`, `log.jsonl` (`train/`, `eval/`,
`time/` keys), `checkpoint.pt` and `replay.pt` (atomic), TensorBoard events if installed.
See docs/rl.md.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import sys
import time
from pathlib import Path

import tyro

from agents.rl.config import TrainConfig


def main(cfg: TrainConfig) -> dict:
    cfg.validate()
    from agents.rl.checkpoint import load_run, resolve_checkpoint

    checkpoint = resolve_checkpoint(cfg.resume) if cfg.resume is not None else None
    # torchrl after the arguments are checked, so `--help` and bad flags answer at once.
    import numpy as np
    import torch

    from agents.provenance import git_commit
    from agents.rl.run_log import RunLog
    from agents.rl.trainer import Trainer

    # 1. Run folder: a new one, or the resumed run's (its saved config wins, except --steps).
    state = replay_state = note = None
    if checkpoint is not None:
        state, replay_state, note = load_run(checkpoint)
        cfg = dataclasses.replace(TrainConfig.from_dict(state["config"]), steps=cfg.steps, resume=cfg.resume)
        run_dir = checkpoint.parent
        if state["frames"] >= cfg.steps:
            raise SystemExit(f"{run_dir} already has {state['frames']} steps; pass a larger --steps to continue")
    else:
        run_name = cfg.run_name or f"{cfg.algo}__{cfg.obs}__{cfg.seed}__{int(time.time())}"
        run_dir = Path(cfg.log.root) / run_name
        if (run_dir / "checkpoint.pt").exists():
            raise SystemExit(f"{run_dir} already holds a run; use --resume {run_dir} or another --run-name")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))

    # 2. Threads and seeds.
    torch.set_num_threads(cfg.optim.torch_threads or len(os.sched_getaffinity(0)))
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    # 3. Networks, loss, optimizer, replay buffer; restored when resuming.
    trainer = Trainer(cfg, run_dir)
    if state is not None:
        trainer.restore(state, replay_state)
    log = RunLog(run_dir, tensorboard=cfg.log.tensorboard)
    log.write(trainer.frames, {"event": "resume" if state is not None else "start", "resume_note": note,
                               "git_commit": git_commit(), "config": cfg.to_dict()})

    # 4. Train (collect, update, log, evaluate, checkpoint) and write the final evaluation.
    final = trainer.train(log)
    log.write(trainer.frames, {"event": "end", **final})
    log.close()
    print(json.dumps({"run_dir": str(run_dir), "frames": trainer.frames, "updates": trainer.updates, **final}))
    return final


if __name__ == "__main__":
    sys.exit(main(tyro.cli(TrainConfig)) and 0)
