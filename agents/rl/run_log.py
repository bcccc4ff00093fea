"""The run's metrics log: JSON lines (`log.jsonl`), plus TensorBoard when it is importable.

Every record is `{"step": <env steps>, "<group>/<name>": value, ...}` with groups `train/`,
`eval/` and `time/`; non-metric records (`event`: start, resume, end) carry notes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

LOG_FILE = "log.jsonl"


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


class RunLog:
    def __init__(self, run_dir: Path, tensorboard: bool = True):
        self.path = Path(run_dir) / LOG_FILE
        self._tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is optional and not a dependency
                pass
            else:
                self._tb = SummaryWriter(str(run_dir))

    def write(self, step: int, record: dict[str, Any]) -> None:
        record = {"step": step, **{k: _jsonable(v) for k, v in record.items()}}
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
        if self._tb is not None:
            for k, v in record.items():
                if "/" in k and isinstance(v, (int, float)):
                    self._tb.add_scalar(k, v, step)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def log_records(path: Path) -> list[dict]:
    """The records of a log file (a run's `log.jsonl` or a published copy), without those a later
    resume superseded: a run stopped between checkpoints had logged steps past the checkpoint it
    resumes from, and the resume logs those steps again."""
    records = []
    with open(path) as f:
        for record in (json.loads(line) for line in f if line.strip()):
            if record.get("event") == "resume":
                records = [r for r in records if r["step"] <= record["step"]]
            records.append(record)
    return records


def read_log(run_dir: Path) -> list[dict]:
    """The records of a run's `log.jsonl` (`log_records`)."""
    return log_records(Path(run_dir) / LOG_FILE)
