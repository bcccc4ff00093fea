"""`evaluate.py` end to end on two tasks, and its refusals of bad flags."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import evaluate  # noqa: E402


def test_oracle_and_aotnet_end_to_end(tmp_path):
    out = tmp_path / "run.json"
    cmd = [sys.executable, str(ROOT / "evaluate.py"), "--policies", "oracle,aotnet", "--tasks",
           "OpenDoor,OpenCabinetDrawer", "--episodes", "2", "--workers", "2", "--out", str(out)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert set(result["summary"]) == {"oracle", "aotnet"}
    rows = result["episodes"]
    assert len(rows) == 2 * 2 * 2
    # Same instances and seeds for both policies.
    key = lambda r: (r["task"], r["object_id"], r["joint"], r["seed"])  # noqa: E731
    assert sorted(map(key, (r for r in rows if r["policy"] == "oracle"))) == \
        sorted(map(key, (r for r in rows if r["policy"] == "aotnet")))
    for r in rows:
        assert {"policy", "task", "category", "object_id", "joint", "seed", "success", "open_fraction",
                "steps", "wall_s"} <= set(r)
    assert all("axis_error_deg" in r for r in rows if r["policy"] == "aotnet")
    # A run other than the published eval.json renders <name>_table.md and <name>_success_by_task.png.
    assert (tmp_path / "run_table.md").exists() and (tmp_path / "run_success_by_task.png").stat().st_size > 0


@pytest.mark.parametrize("flags, message", [
    (dict(policies="oracle,alphago"), "valid policies"),
    (dict(tasks="OpenTheFridge"), "valid tasks"),
    (dict(num_points=0), "--num-points must be >= 1"),
    (dict(table=True, num_points=8192), "give --out"),
])
def test_bad_flags_are_refused(flags, message, capsys):
    with pytest.raises(SystemExit, match=message):
        evaluate.main(evaluate.EvalConfig(**flags))


def test_a_missing_checkpoint_names_the_command_that_trains_it(tmp_path, monkeypatch):
    from agents import evaluation as ev

    spec = ev.POLICIES["tqc/raw_jp"]
    monkeypatch.setitem(ev.POLICIES, spec.name, dataclasses.replace(spec, checkpoint=tmp_path / "none.pt"))
    with pytest.raises(SystemExit, match="python train_rl.py --algo tqc --obs raw_jp"):
        evaluate.main(evaluate.EvalConfig(policies="tqc/raw_jp"))


def test_a_missing_optional_dependency_is_named_with_its_install(tmp_path, monkeypatch):
    from agents import evaluation as ev

    spec = ev.POLICIES["sb3-sac/raw_jp"]
    (tmp_path / "sb3.zip").touch()  # the checkpoint is there; the library is not
    monkeypatch.setitem(ev.POLICIES, spec.name, dataclasses.replace(
        spec, checkpoint=tmp_path / "sb3.zip", requires=("no_such_module", "pip install it")))
    with pytest.raises(SystemExit, match="pip install it"):
        evaluate.main(evaluate.EvalConfig(policies="sb3-sac/raw_jp"))


def test_empty_dataset_dir_is_refused(tmp_path):
    with pytest.raises(SystemExit, match=str(tmp_path)):
        evaluate.main(evaluate.EvalConfig(asset_source="partnet", dataset_dir=tmp_path))
