"""Where a result came from, recorded beside it: the command, the code's commit, the machine, the time."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str | None:
    """`git <args>`'s stripped output in the repository, or None outside a git checkout."""
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def git_commit() -> str | None:
    """The repository's HEAD commit, or None outside a git checkout."""
    return _git("rev-parse", "HEAD")


def git_dirty() -> bool | None:
    """Whether tracked files other than docs and results differ from HEAD (then the commit alone
    does not say what ran), or None outside a git checkout."""
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!*.md", ":!results")
    return None if status is None else bool(status)


def run_record(wall_s: float) -> dict:
    """This process's command line, the wall time it took (s), the CPU count, the commit (and whether
    tracked files differed from it) and the UTC date."""
    return {
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "wall_s": round(wall_s, 1),
        "cpu_count": os.cpu_count(),
        "git_commit": git_commit() or "unknown",
        "git_dirty": git_dirty(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
