"""`scripts/failure_sources.py`: what lost an AOTNet episode, the grasp or the joint."""

import json
from pathlib import Path

import pytest

from script_module import load_script

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fs():
    return load_script("failure_sources")


def _opened(aotnet=False, joint=False, grasp=False, oracle=True) -> dict:
    return {"aotnet": aotnet, "aotnet_grasp+true_joint": joint, "oracle_grasp+aotnet_joint": grasp, "oracle": oracle}


def test_the_swapped_variant_that_opens_names_the_component_that_lost(fs):
    assert fs.source_of(_opened(grasp=True)) == "grasp"
    assert fs.source_of(_opened(joint=True)) == "joint"
    assert fs.source_of(_opened(joint=True, grasp=True)) == "either"
    assert fs.source_of(_opened()) == "both"
    assert fs.source_of(_opened(grasp=True, oracle=False)) == "not solvable"
    assert fs.source_of(_opened(aotnet=True)) == "reproduction"


def test_bad_input_is_refused_clearly(fs, tmp_path):
    with pytest.raises(ValueError, match="unknown variant"):
        fs.SwappedAgent("oracle_joint")
    with pytest.raises(ValueError, match="unknown task 'OpenDor'"):
        fs.failed_episodes({"episodes": []}, "OpenDor")
    with pytest.raises(FileNotFoundError):
        fs.main(fs.Config(results=tmp_path / "missing.json"))
    (tmp_path / "other.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(ValueError, match="not an evaluator JSON"):
        fs.main(fs.Config(results=tmp_path / "other.json"))
    table = json.loads((REPO / "results" / "eval.json").read_text())
    (tmp_path / "won.json").write_text(json.dumps({"config": table["config"], "episodes": [
        e for e in table["episodes"] if e["policy"] == "aotnet" and e["success"]][:2]}))
    with pytest.raises(ValueError, match="no failed aotnet episode"):
        fs.main(fs.Config(results=tmp_path / "won.json"))


def test_a_failed_table_episode_is_rerun_as_the_evaluator_ran_it(fs, tmp_path):
    """The committed table's first failed AOTNet episode (of a task whose episodes the oracle all
    opens), four ways: the `aotnet` re-run must reach the evaluator's maximum opening exactly (the
    same instance, seed and controller), and the oracle must open it."""
    table = REPO / "results" / "eval.json"
    episodes = json.loads(table.read_text())["episodes"]
    oracle_fails = {e["task"] for e in episodes if e["policy"] == "oracle" and not e["success"]}
    task = next(e["task"] for e in episodes if e["policy"] == "aotnet" and not e["success"] and e["task"] not in oracle_fails)
    out = fs.main(fs.Config(results=table, out=tmp_path / "sources.json", tasks=task, limit=1))
    (row,) = out["episodes"]
    assert row["reproduced"], row
    assert row["success"]["oracle"] and not row["success"]["aotnet"]
    assert set(row["max_open_fraction"]) == set(fs.VARIANTS)
    assert json.loads((tmp_path / "sources.json").read_text())["summary"] == out["summary"]
