"""The Makefile's benchmark targets run every script in bench/ (a new one is not silently skipped)."""

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _make_list(text: str, name: str) -> set[str]:
    match = re.search(rf"^{name} = (.+)$", text, re.MULTILINE)
    assert match, f"Makefile defines no {name}"
    return set(match.group(1).split())


def test_make_bench_and_make_measure_run_every_bench_script_once():
    text = (REPO / "Makefile").read_text()
    speed, measurements = _make_list(text, "SPEED_BENCHES"), _make_list(text, "MEASUREMENTS")
    scripts = {f"bench/{p.name}" for p in (REPO / "bench").glob("*.py")}
    assert not speed & measurements
    assert speed | measurements == scripts
    assert all((REPO / s).is_file() for s in speed | measurements)
