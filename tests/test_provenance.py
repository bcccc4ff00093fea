"""`agents.provenance`: what a result file records about the run that made it."""

import re
import sys

from agents.provenance import git_commit, run_record


def test_run_record_names_the_command_commit_and_wall_time(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["bench/x.py", "--out", "a b.json"])
    record = run_record(12.345)
    assert record["command"] == "python bench/x.py --out 'a b.json'"  # quoted: it can be pasted back
    assert record["wall_s"] == 12.3
    commit = git_commit()
    assert record["git_commit"] == (commit or "unknown")
    assert commit is None or re.fullmatch(r"[0-9a-f]{40}", commit)
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", record["date"])
