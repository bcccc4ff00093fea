"""`scripts/oracle_grasps.py` on one procedural slide switch whose knob the oracle's best grasp opens
(results/oracle_solvability.json) but its third, a pinch from above, does not: the tool must show both."""

import re

import pytest
from script_module import load_script

KEY = "proc_Switch_100003:joint_1"  # the middle knob of a three-gang slide switch


@pytest.fixture(scope="module")
def script():
    return load_script("oracle_grasps")


def test_rank_lists_the_grasps_best_first_with_their_collisions(script, capsys):
    script.main(["rank", "--key", KEY])
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith(f"{KEY}: prismatic")
    rows = [line for line in out.splitlines() if re.match(r"\s*\d+ ", line)]
    assert len(rows) >= 4
    # The best two come in from the knob's sides freely, closing across the knob and the plate
    # behind it (so their path "jams"); the third from above; the last reaches below the floor in
    # the model (the hand is wider than the knob is high above it).
    assert re.search(r"approach \[[- ]0\. +-?1\. ", rows[0]) and re.search(r"\| in 0 path [1-9]", rows[0])
    assert re.search(r"approach \[[- ]0\. +-?0\. +-1\.", rows[2])
    assert "| in ground" in rows[3]


def test_try_runs_each_grasp_alone_and_the_pinch_from_above_loses_the_knob(script, capsys):
    script.main(["try", "--key", KEY, "--top", "3"])
    rows = capsys.readouterr().out.splitlines()[-3:]
    assert "-> OPENED" in rows[0] and "-> lost" in rows[2]


def test_bad_keys_and_grasp_indices_are_refused(script):
    with pytest.raises(SystemExit, match="<object_id>:<joint>"):
        script.main(["rank", "--key", "proc_Switch_100003"])
    with pytest.raises(SystemExit, match="--grasp must be in"):
        script.main(["trace", "--key", KEY, "--grasp", "99"])
