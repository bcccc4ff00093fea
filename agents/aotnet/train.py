"""Train one of AOTNet's networks on streamed synthetic AOT renders.

    python -m agents.aotnet.train --net geometric --out results/checkpoints/aotnet/geometric
    python -m agents.aotnet.train --net kinematic --encoder paper --steps 20000
    torchrun --nproc-per-node 2 -m agents.aotnet.train --net kinematic   # DDP: gloo on CPU, nccl on GPU

Files under `--out`:
- `checkpoint.pt`: the whole training state (network, optimizer, step, epoch log, partial-epoch
  sums, wall time), written atomically (write to a temporary file, then rename) every
  `--ckpt-every` steps, at each epoch end and when the run stops. `--resume` continues from it;
  since batch i is a pure function of (seed, i, rank), the resumed run equals an uninterrupted one.
- `log.jsonl`: one JSON record per epoch (training loss terms, held-out metrics, and for the
  geometric net the gradient norm that the Point2Mesh term alone sends into the estimator heads).
- `config.json`, and at the end `weights.pt` + `weights.json` (network only, stored as float16,
  with the command, seed, wall time and git commit that made it). `--export-to DIR` also copies them into DIR as
  `<net>.pt` / `<net>.json` (the shipped weights live in `agents/aotnet/weights/`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import torch
import torch.distributed as dist
import tyro
from torch import nn
from tqdm import tqdm

from agents.aotnet import data as synth
from agents.aotnet.encoder import EncoderConfig, Preset
from agents.aotnet.losses import AxisLoss, geometric_loss, kinematic_loss
from agents.aotnet.metrics import geometric_metrics, kinematic_metrics
from agents.aotnet.model import build, checkpoint_payload, half_precision
from agents.provenance import git_commit


@dataclass
class TrainConfig:
    net: Literal["geometric", "kinematic"] = "geometric"
    """Which network to train."""
    encoder: Preset = "default"
    """Encoder size: `paper` is the paper's Point-BERT (2048 pts, 128x32 groups, 12 layers, 6 heads)."""
    batch_size: int = 16
    """Samples per step and per process."""
    steps: int = 2000
    """Total optimizer steps of the run."""
    steps_per_epoch: int = 50
    """Steps between two log records (the data is an endless stream; an epoch is a log period)."""
    lr: float = 5e-4
    """Peak AdamW learning rate (linear warm-up, then cosine decay to 5 % over `steps`)."""
    warmup_steps: int = 50
    """Linear warm-up length."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    p2m_weight: float = 1.0
    """Weight of the Point2Mesh term in the geometric loss."""
    axis_loss: AxisLoss = "signed"
    """The kinematic net's revolute-axis term: `signed` (1 - cos; the shipped weights') or `line`
    (1 - |cos|, either sign: it learns some of the axis' line where `signed` learned none; docs/aotnet.md)."""
    correspondence: bool = True
    """Give the kinematic net its correspondence head (where each initial group went; the joint solved
    from the matches, `agents/aotnet/correspondence.py`). The weights shipped before session 36 had none."""
    grad_clip: float = 1.0
    """Global gradient-norm clip."""
    seed: int = 0
    """Seeds the network's initialization and the data stream."""
    out: Path = Path("results/checkpoints/aotnet/run")
    """Run folder (checkpoint, log, weights)."""
    resume: bool = False
    """Continue from `out/checkpoint.pt` (an error if it does not exist)."""
    max_steps: int | None = None
    """Stop after this many steps in this invocation (checkpointed; continue with `--resume`)."""
    ckpt_every: int = 25
    """Checkpoint period in steps."""
    eval_batches: int = 1
    """Held-out batches evaluated at each epoch end."""
    eval_batch_size: int = 32
    """Size of each held-out batch."""
    threads: int | None = None
    """torch intra-op threads (default: torch's choice)."""
    progress: bool = True
    """Show a progress bar (rank 0 only)."""
    export_to: Path | None = None
    """At the end, also copy the weights to `<export_to>/<net>.pt` and `<net>.json`."""
    data: synth.DataConfig = field(default_factory=synth.DataConfig)
    """Synthetic data generation."""


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _atomic_write_text(text: str, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def learning_rate(cfg: TrainConfig, step: int) -> float:
    """LR at `step` (a pure function of the step, so a resumed run follows the same schedule)."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


def _to(batch, device):
    return type(batch)(**{k: v.to(device) for k, v in vars(batch).items()})


def compute_loss(model: nn.Module, batch, cfg: TrainConfig) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    names = (model.module if hasattr(model, "module") else model).names
    if cfg.net == "geometric":
        return geometric_loss(model(batch.cloud), batch, names, cfg.p2m_weight)
    return kinematic_loss(model(batch.initial, batch.final), batch, cfg.axis_loss)


def evaluate(model: nn.Module, cfg: TrainConfig, device: torch.device) -> dict:
    """Held-out metrics; for the geometric net also the Point2Mesh term's gradient norm on the
    estimator heads (proof that this term alone trains the estimator)."""
    model.eval()
    seed = synth.held_out_seed(cfg.seed)
    make = synth.geometric_batch if cfg.net == "geometric" else synth.kinematic_batch
    records = []
    for i in range(cfg.eval_batches):
        batch = _to(make(cfg.eval_batch_size, synth.batch_seed(seed, i), cfg.data), device)
        if cfg.net == "geometric":
            out = model(batch.cloud)
            _, terms = geometric_loss(out, batch, model.names, cfg.p2m_weight)
            est = [p for p in model.heads.estimators.parameters()]
            grads = torch.autograd.grad(terms["point2mesh"], est, allow_unused=True)
            g = math.sqrt(sum(float(x.pow(2).sum()) for x in grads if x is not None))
            m = geometric_metrics(out, batch.template_id.cpu(), batch.params.cpu(), batch.param_mask.cpu(),
                                  model.names)
            records.append({"accuracy": m["accuracy"], "point2mesh": float(terms["point2mesh"].detach()),
                            "p2m_grad_norm_estimator": g, "per_template": m["per_template"]})
        else:
            with torch.no_grad():
                out = model(batch.initial, batch.final)
            records.append(kinematic_metrics({k: v.cpu() for k, v in out.items()}, batch.kind.cpu(),
                                             batch.axis.cpu(), batch.pivot.cpu()))
    model.train()
    res = records[0]
    for key in res:  # average scalar metrics over the held-out batches
        if isinstance(res[key], float):
            res[key] = sum(r[key] for r in records) / len(records)
    return res


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) training; returns the final state summary."""
    distributed = "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1
    device = torch.device("cpu")
    if distributed:
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)
        rank, world = dist.get_rank(), dist.get_world_size()
        if backend == "nccl":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
            torch.cuda.set_device(device)
    else:
        rank, world = 0, 1
        if torch.cuda.is_available():
            device = torch.device("cuda")
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    main = rank == 0
    cfg.out.mkdir(parents=True, exist_ok=True)
    ckpt_path = cfg.out / "checkpoint.pt"

    torch.manual_seed(cfg.seed)
    net = build(cfg.net, EncoderConfig.preset(cfg.encoder), cfg.correspondence).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    state = {"step": 0, "epochs": [], "sums": {}, "sum_steps": 0, "wall_s": 0.0}
    if cfg.resume:
        if not ckpt_path.is_file():
            raise FileNotFoundError(f"--resume given but {ckpt_path} does not exist; drop --resume to start fresh")
        blob = torch.load(ckpt_path, map_location=device, weights_only=False)
        if blob["config"]["net"] != cfg.net or blob["config"]["encoder"] != cfg.encoder:
            raise ValueError(f"{ckpt_path} is a {blob['config']['net']}/{blob['config']['encoder']} run; "
                             f"resume it with the same --net and --encoder")
        had_head = blob["config"].get("correspondence", False)  # runs before session 36 had none
        if cfg.net == "kinematic" and had_head != cfg.correspondence:
            raise ValueError(f"{ckpt_path} was trained with correspondence={had_head}; "
                             f"resume it with the same --correspondence / --no-correspondence")
        net.load_state_dict(blob["network"]["state_dict"])
        opt.load_state_dict(blob["optimizer"])
        state = blob["state"]
    elif main and ckpt_path.exists():
        raise FileExistsError(f"{ckpt_path} exists; pass --resume to continue it or choose another --out")
    if main:
        _atomic_write_text(json.dumps(_jsonable(asdict(cfg)), indent=2), cfg.out / "config.json")
    model = nn.parallel.DistributedDataParallel(net) if distributed else net

    def save() -> None:
        if main:
            _atomic_save({"network": checkpoint_payload(net), "optimizer": opt.state_dict(), "state": state,
                          "config": _jsonable(asdict(cfg))}, ckpt_path)

    start, t0 = state["step"], time.perf_counter()
    stop = cfg.steps if cfg.max_steps is None else min(cfg.steps, start + cfg.max_steps)
    batches = synth.stream(cfg.net, cfg.batch_size, cfg.seed, start=start, rank=rank, world=world, cfg=cfg.data)
    bar = tqdm(total=cfg.steps, initial=start, disable=not (main and cfg.progress), desc=f"aotnet {cfg.net}")
    while state["step"] < stop:
        step = state["step"]
        for group in opt.param_groups:
            group["lr"] = learning_rate(cfg, step)
        loss, terms = compute_loss(model, _to(next(batches), device), cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
        opt.step()
        state["step"] = step + 1
        state["sum_steps"] += 1
        for k, v in {"loss": loss, **terms}.items():
            state["sums"][k] = state["sums"].get(k, 0.0) + float(v.detach())
        bar.update(1)
        bar.set_postfix(loss=f"{float(loss.detach()):.4f}")
        epoch_end = state["step"] % cfg.steps_per_epoch == 0 or state["step"] == cfg.steps
        if epoch_end:
            state["wall_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            record = {"epoch": len(state["epochs"]) + 1, "step": state["step"], "lr": learning_rate(cfg, step),
                      "wall_s": round(state["wall_s"], 2),
                      "train": {k: v / state["sum_steps"] for k, v in state["sums"].items()}}
            if main:
                record["held_out"] = evaluate(net, cfg, device)
            state["epochs"].append(record)
            state["sums"], state["sum_steps"] = {}, 0
            if main:
                _atomic_write_text("".join(json.dumps(r) + "\n" for r in state["epochs"]), cfg.out / "log.jsonl")
        if epoch_end or state["step"] % cfg.ckpt_every == 0 or state["step"] == stop:
            if not epoch_end:
                state["wall_s"] += time.perf_counter() - t0
                t0 = time.perf_counter()
            save()
    bar.close()
    if main and state["step"] >= cfg.steps:
        _write_weights(net, cfg, state)
    if distributed:
        dist.barrier()
        dist.destroy_process_group()
    return {"step": state["step"], "epochs": len(state["epochs"]), "wall_s": state["wall_s"]}


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return str(x) if isinstance(x, Path) else x


def _write_weights(net: nn.Module, cfg: TrainConfig, state: dict) -> None:
    payload = half_precision(checkpoint_payload(net))
    meta = {"net": cfg.net, "encoder": cfg.encoder, "seed": cfg.seed, "steps": state["step"],
            "batch_size": cfg.batch_size, "wall_s": round(state["wall_s"], 1),
            "command": " ".join(["python -m agents.aotnet.train", *sys.argv[1:]]),
            "git_commit": git_commit(), "templates": net.names,
            "final_held_out": state["epochs"][-1].get("held_out") if state["epochs"] else None,
            "config": _jsonable(asdict(cfg))}
    payload["meta"] = meta
    _atomic_save(payload, cfg.out / "weights.pt")
    _atomic_write_text(json.dumps(meta, indent=2), cfg.out / "weights.json")
    if cfg.export_to is not None:
        cfg.export_to.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(cfg.out / "weights.pt", cfg.export_to / f"{cfg.net}.pt")
        shutil.copyfile(cfg.out / "weights.json", cfg.export_to / f"{cfg.net}.json")


def main() -> None:
    train(tyro.cli(TrainConfig))


if __name__ == "__main__":
    main()
