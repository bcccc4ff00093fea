"""`train_rl.py` end to end in a subprocess: a TQC raw_jp smoke run, its checkpoint and log, `--resume`.

The run uses the stand-in env of `tests/rl_standin_env.py` (by `--env.env-id`), small networks
and a few updates, so it takes seconds. `test_smoke_run_real_env` runs the first part on the real
`AOT/OpenDoor-v0` (about a minute: the process compiles lavapipe's pipelines for its first camera).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
STANDIN = "rl_standin_env:AOTStandIn/OpenThing-v0"
FAST = ["--network.hidden", "32", "32", "--network.vector-hidden", "32", "--collector.frames-per-batch", "50",
        "--collector.init-random-frames", "100", "--optim.utd-ratio", "0.2", "--optim.batch-size", "32",
        "--eval.every", "200", "--eval.episodes", "2", "--log.every", "100", "--log.checkpoint-every", "100",
        "--log.no-progress-bar", "--optim.torch-threads", "1"]


def train_rl(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "tests"), str(REPO)]), PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, str(REPO / "train_rl.py"), *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def read_log(run: Path) -> list[dict]:
    """Every line of the run's log file as written (`agents.rl.run_log.read_log` drops superseded ones)."""
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def test_tqc_raw_jp_smoke_run_then_resume(tmp_path):
    run = tmp_path / "tqc__raw_jp__0__smoke"
    common = ["--log.root", str(tmp_path), *FAST]
    first = train_rl("--algo", "tqc", "--obs", "raw_jp", "--steps", "250", "--seed", "0",
                     "--env.env-id", STANDIN, "--run-name", run.name, *common)
    assert first.returncode == 0, first.stderr[-3000:]
    assert (run / "checkpoint.pt").is_file() and (run / "replay.pt").is_file()
    assert not list(run.glob("*.tmp"))  # atomic writes leave no temporary files behind
    assert json.loads((run / "config.json").read_text())["algo"] == "tqc"
    records = read_log(run)
    keys = set().union(*records)
    assert any(k.startswith("train/") for k in keys) and any(k.startswith("time/") for k in keys)
    assert "eval/success_rate" in keys
    end = records[-1]
    assert end["event"] == "end" and end["step"] == 250 and 0.0 <= end["eval/success_rate"] <= 1.0
    updates_before = [r["train/updates"] for r in records if "train/updates" in r][-1]
    # Updates start with the batch that completes the 100-step warm-up: (250 - 50) x 0.2.
    assert updates_before == 40

    second = train_rl("--resume", str(run), "--steps", "400", *common)
    assert second.returncode == 0, second.stderr[-3000:]
    records = read_log(run)
    resume = next(r for r in records if r.get("event") == "resume")
    assert resume["step"] == 250 and resume["resume_note"] is None  # replay buffer restored, nothing lost
    # After the resume, records fall on multiples of --log.every (100) from step 0, as without one.
    assert [r["step"] for r in records if "train/updates" in r and r["step"] > 250] == [300, 400]
    assert records[-1]["event"] == "end" and records[-1]["step"] == 400
    updates_after = [r["train/updates"] for r in records if "train/updates" in r][-1]
    assert updates_after == updates_before + 30  # no second warm-up: it continued training at once

    # The evaluator's view: export the actor alone, load it as an Agent, act on a stand-in observation.
    from agents.rl.policy import export_policy, load_policy
    from rl_standin_env import StandInOpenEnv

    exported = export_policy(run, tmp_path / "tqc__raw_jp.pt")
    assert exported.stat().st_size < (run / "checkpoint.pt").stat().st_size / 3
    from agents.provenance import git_commit

    budget = json.loads(exported.with_suffix(".json").read_text())
    assert budget["frames"] == 400 and budget["run"] == run.name
    assert budget.get("trained_on_commits", []) == ([git_commit()] * 2 if git_commit() else [])  # start, resume
    agent = load_policy(exported)
    env = StandInOpenEnv(obs_mode="raw_jp")
    obs, info = env.reset(seed=1)
    agent.reset(obs, info)
    action = agent.act(obs, info)
    assert action.shape == env.action_space.shape and env.action_space.contains(action.astype("float32"))
    assert (load_policy(run).act(obs, info) == action).all()  # same actor from the full checkpoint

    # Without replay.pt the resume still works and says what it lost.
    (run / "replay.pt").unlink()
    third = train_rl("--resume", str(run), "--steps", "450", *common)
    assert third.returncode == 0, third.stderr[-3000:]
    resume = [r for r in read_log(run) if r.get("event") == "resume"][-1]
    assert resume["step"] == 400 and "replay buffer is lost" in resume["resume_note"]


@pytest.mark.parametrize("flag,bad,valid", [("--algo", "ppo", ["sac", "tqc"]),
                                            ("--obs", "pixels", ["raw", "raw_jp", "aot"])])
def test_unknown_algo_or_obs_is_a_clear_error(flag, bad, valid):
    res = train_rl(flag, bad, "--steps", "10", timeout=60)
    assert res.returncode != 0
    message = res.stderr + res.stdout
    assert bad in message and all(v in message for v in valid), message[-2000:]


def test_resume_of_missing_run_names_the_fix(tmp_path):
    res = train_rl("--resume", str(tmp_path / "nope"), "--steps", "10", timeout=60)
    assert res.returncode != 0 and "pass --resume a run folder" in res.stderr


def test_smoke_run_real_env(tmp_path):
    run = tmp_path / "real"
    # The real AOT/OpenDoor-v0 env (train and test splits) behind the same CLI, with small networks.
    res = train_rl("--algo", "tqc", "--obs", "raw_jp", "--steps", "300", "--env.task", "OpenDoor",
                   "--network.hidden", "32", "32", "--network.vector-hidden", "32", "--optim.batch-size", "32",
                   "--collector.init-random-frames", "100", "--eval.every", "0", "--eval.episodes", "1",
                   "--log.root", str(tmp_path), "--run-name", run.name, "--log.no-progress-bar", timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    end = read_log(run)[-1]
    assert end["event"] == "end" and end["step"] == 300 and end["eval/episode_length"] > 0
    assert (run / "checkpoint.pt").is_file()
    # (`--resume` is the stand-in test's: the same code path, without a second minute of start-up.)


def test_log_readers_drop_the_steps_a_resume_superseded(tmp_path):
    # A run stopped after logging step 2500 resumes from its checkpoint at 2000 and logs 2500 again.
    from agents.rl.policy import _segment_ends
    from agents.rl.run_log import read_log as read_kept_log

    records = [{"step": 0, "event": "start"}, *({"step": s, "time/elapsed_s": s / 10} for s in (1000, 2000, 2500)),
               {"step": 2000, "event": "resume"}, {"step": 2500, "time/elapsed_s": 40.0}]
    (tmp_path / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    kept = read_kept_log(tmp_path)
    assert [r["step"] for r in kept] == [0, 1000, 2000, 2000, 2500]
    assert kept[-1]["time/elapsed_s"] == 40.0  # the resumed segment's record, not the lost one
    # The wall time then counts the first segment up to the checkpoint the resume started from.
    assert sum(_segment_ends([r["time/elapsed_s"] for r in kept if "time/elapsed_s" in r])) == 200.0 + 40.0
