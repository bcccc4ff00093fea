"""Atomic checkpoints of an RL run: networks, optimizer, counters, RNG, config and replay buffer.

Two files in the run folder, each written to a temporary file and renamed over the old one
(`os.replace` is atomic on POSIX), so a crash mid-write never leaves a truncated checkpoint:

- `checkpoint.pt`: config, loss module (actor, critics, target critics, temperature), optimizer,
  frame and update counters, torch/numpy RNG states, the goal-cloud bank;
- `replay.pt`: the replay buffer's storage, tagged with the same frame counter.

What a resume cannot restore, stated in the log as `resume_note`: the envs' in-progress episodes
(they restart at a fresh reset, seeded from `seed + frames`), and the replay buffer when
`replay.pt` is missing or from another frame count (then it refills, with random actions again
for `collector.init_random_frames` steps).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torchrl.data import TensorDictReplayBuffer

CHECKPOINT = "checkpoint.pt"
REPLAY = "replay.pt"


def atomic_save(obj: Any, path: Path) -> None:
    """`torch.save` to `<path>.tmp`, flushed to disk, then renamed over `path`."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def replay_contents(buffer: TensorDictReplayBuffer) -> dict:
    """The filled part of a replay buffer, oldest transition first (not the preallocated capacity).

    A `LazyTensorStorage`'s own `state_dict` holds all `replay.size` rows even when few are filled
    (83 MB for 400 transitions), so only the filled rows are saved.
    """
    n = len(buffer)
    if n == 0:
        return {"data": None}
    data = buffer.storage.get(slice(0, n))
    cursor = buffer.state_dict()["_writer"]["_cursor"]
    if n == buffer.storage.max_size and cursor:  # wrapped around: the oldest row sits at the cursor
        data = torch.cat([data[cursor:], data[:cursor]])
    return {"data": data.clone()}


def restore_replay(buffer: TensorDictReplayBuffer, contents: dict) -> None:
    """Refill an empty buffer with `replay_contents`; eviction then continues oldest first."""
    if contents["data"] is not None:
        buffer.extend(contents["data"])


def resolve_checkpoint(path: str | Path) -> Path:
    """A run folder or a `checkpoint.pt` path -> the checkpoint file, with an error naming the fix."""
    path = Path(path)
    file = path / CHECKPOINT if path.is_dir() else path
    if not file.is_file():
        raise FileNotFoundError(f"no checkpoint at {file}; pass --resume a run folder (runs/<run name>) "
                                f"or its {CHECKPOINT}")
    return file


def save_run(run_dir: Path, state: dict, replay_state: dict | None) -> None:
    """Write the replay buffer first, then the checkpoint that names its frame count."""
    if replay_state is not None:
        atomic_save({"frames": state["frames"], "buffer": replay_state}, run_dir / REPLAY)
    atomic_save(state, run_dir / CHECKPOINT)


def load_run(checkpoint: Path) -> tuple[dict, dict | None, str | None]:
    """(state, replay state or None, note of what is lost or None)."""
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    replay_file = checkpoint.parent / REPLAY
    if not replay_file.is_file():
        return state, None, f"{REPLAY} missing: the replay buffer is lost and refills from scratch"
    replay = torch.load(replay_file, map_location="cpu", weights_only=False)
    if replay["frames"] != state["frames"]:
        return state, None, (f"{REPLAY} is from frame {replay['frames']}, the checkpoint from "
                             f"{state['frames']}: the replay buffer is dropped and refills from scratch")
    return state, replay["buffer"], None
