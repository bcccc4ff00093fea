"""AOTNet training: per-epoch JSON log, atomic checkpoints, exact resume, DDP on 2 CPU processes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from agents.aotnet.model import load_network
from agents.aotnet.train import TrainConfig, learning_rate, train

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(net="kinematic", encoder="tiny", batch_size=2, steps=4, steps_per_epoch=2, eval_batch_size=4,
            ckpt_every=1, progress=False)


def _weights(out: Path) -> dict:
    """The final full-precision network state of a run."""
    return torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=False)["network"]["state_dict"]


def _log(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]


def test_interrupted_then_resumed_run_equals_an_uninterrupted_one(tmp_path):
    train(TrainConfig(**TINY, out=tmp_path / "whole"))
    train(TrainConfig(**TINY, out=tmp_path / "cut", max_steps=3))  # stops after step 3 of 4, mid-epoch
    assert not (tmp_path / "cut" / "weights.pt").exists()
    assert not list((tmp_path / "cut").glob("*.tmp"))  # atomic writes leave no temporaries
    train(TrainConfig(**TINY, out=tmp_path / "cut", resume=True))
    a, b = _weights(tmp_path / "whole"), _weights(tmp_path / "cut")
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)
    log_a, log_b = _log(tmp_path / "whole"), _log(tmp_path / "cut")
    assert [r["epoch"] for r in log_b] == [1, 2]  # one record per epoch, none lost or repeated
    for ra, rb in zip(log_a, log_b, strict=True):
        assert ra["train"] == pytest.approx(rb["train"], rel=1e-5)
    meta = json.loads((tmp_path / "cut" / "weights.json").read_text())
    assert meta["seed"] == 0 and meta["steps"] == 4 and "command" in meta and "git_commit" in meta
    shipped = load_network(tmp_path / "cut" / "weights.pt")  # float16 on disk, float32 once loaded
    for k, v in shipped.state_dict().items():
        assert v.dtype == a[k].dtype
        torch.testing.assert_close(v, a[k], rtol=1e-2, atol=1e-3)


def test_a_fresh_run_refuses_to_overwrite_and_resume_needs_a_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="drop --resume"):
        train(TrainConfig(**TINY, out=tmp_path / "none", resume=True))
    train(TrainConfig(**TINY, out=tmp_path / "run", max_steps=1))
    with pytest.raises(FileExistsError, match="--resume"):
        train(TrainConfig(**TINY, out=tmp_path / "run"))
    with pytest.raises(ValueError, match="same --net"):
        train(TrainConfig(**dict(TINY, net="geometric"), out=tmp_path / "run", resume=True))


def test_geometric_log_shows_point2mesh_gradient_into_the_estimator(tmp_path):
    train(TrainConfig(**dict(TINY, net="geometric", steps=2), out=tmp_path))
    rec = _log(tmp_path)[-1]
    assert rec["held_out"]["p2m_grad_norm_estimator"] > 0
    assert rec["train"]["point2mesh"] > 0


def test_learning_rate_schedule_warms_up_then_decays():
    cfg = TrainConfig(steps=100, warmup_steps=10, lr=1e-3)
    lrs = [learning_rate(cfg, s) for s in range(100)]
    assert lrs[0] < lrs[9] == pytest.approx(1e-3) and lrs[99] < lrs[50] < lrs[10]


TORCHRUN = Path(sys.executable).parent / "torchrun"


@pytest.mark.skipif(not TORCHRUN.exists(), reason="torchrun is not installed next to this python")
def test_ddp_with_two_cpu_processes(tmp_path):
    args = [f"--{k.replace('_', '-')}" if v is True else f"--{k.replace('_', '-')}={v}" for k, v in TINY.items()
            if v is not False]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([str(TORCHRUN), "--standalone", "--nproc-per-node", "2", "-m", "agents.aotnet.train",
                        *args, "--no-progress", "--out", str(tmp_path)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "weights.pt").exists()
    log = _log(tmp_path)
    assert len(log) == 2 and all(rec["train"]["loss"] > 0 for rec in log)
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["batch_size"] == 2


def test_the_axis_loss_option_reaches_the_training_and_the_log_reports_the_line_error(tmp_path):
    for loss in ("signed", "line"):
        train(TrainConfig(**dict(TINY, steps=2, batch_size=8), out=tmp_path / loss, axis_loss=loss))
    assert json.loads((tmp_path / "line" / "config.json").read_text())["axis_loss"] == "line"
    held_out = _log(tmp_path / "line")[-1]["held_out"]
    assert 0 <= held_out["axis_line_error_deg_median"] <= 90  # a line is at most 90 degrees off
    a, b = _weights(tmp_path / "signed"), _weights(tmp_path / "line")
    # Another loss, other gradients (of 8 pairs, some turn against the untrained axis guess).
    assert any(not torch.equal(a[k], b[k]) for k in a)


def test_the_correspondence_option_reaches_the_network_its_log_and_its_shipped_weights(tmp_path):
    train(TrainConfig(**dict(TINY, steps=2), out=tmp_path / "with"))
    train(TrainConfig(**dict(TINY, steps=2), out=tmp_path / "without", correspondence=False))
    held_out = _log(tmp_path / "with")[-1]["held_out"]
    assert 0 <= held_out["matched_axis_line_error_deg_median"] <= 90
    assert "matched_axis_error_deg_median" not in _log(tmp_path / "without")[-1]["held_out"]
    assert _log(tmp_path / "with")[-1]["train"]["match_ce"] > 0
    assert load_network(tmp_path / "with" / "weights.pt").correspondence is not None
    assert load_network(tmp_path / "without" / "weights.pt").correspondence is None
    with pytest.raises(ValueError, match="correspondence"):  # resuming with the other head is refused
        train(TrainConfig(**dict(TINY, steps=4), out=tmp_path / "with", resume=True, correspondence=False))
