"""`agents.provenance`: what a result file records about the run that made it."""

import re
import sys

from agents.provenance import git_commit, git_dirty, run_record


def test_run_record_names_the_command_commit_and_wall_time(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["bench/x.py", "--out", "a b.json"])
    record = run_record(12.345)
    assert record["command"] == "python bench/x.py --out 'a b.json'"  # quoted: it can be pasted back
    assert record["wall_s"] == 12.3
    commit = git_commit()
    assert record["git_commit"] == (commit or "unknown")
    assert commit is None or re.fullmatch(r"[0-9a-f]{40}", commit)
    assert record["git_dirty"] == git_dirty() and record["git_dirty"] in (True, False, None)
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", record["date"])


def test_git_dirty_sees_an_edit_to_tracked_code_only(tmp_path, monkeypatch):
    import subprocess

    import agents.provenance as provenance

    run = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)
    commit = lambda: run("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "x")
    run("init", "-q")
    (tmp_path / "f.txt").write_text("a\n")
    run("add", "f.txt")
    commit()
    monkeypatch.setattr(provenance, "REPO", tmp_path)
    (tmp_path / "new.txt").write_text("untracked\n")
    (tmp_path / "notes.md").write_text("a\n")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "r.json").write_text("{}\n")
    run("add", "notes.md", "results/r.json")
    commit()
    (tmp_path / "notes.md").write_text("b\n")  # docs and results are not what ran either
    (tmp_path / "results" / "r.json").write_text("[]\n")
    assert provenance.git_dirty() is False  # (and untracked files are not)
    (tmp_path / "f.txt").write_text("b\n")
    assert provenance.git_dirty() is True
