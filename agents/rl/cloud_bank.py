"""Goal clouds stored once per episode for the replay buffer.

A transition of the `raw` representation carries two (P, 3) clouds, twice (observation and next
observation): about 100 kB, 50x more than everything else. The clouds are static within an episode,
so `CloudBank.compress` replaces them by one int64 `cloud_id` before the transitions enter the
replay buffer, and `CloudBank.decompress` (a replay-buffer transform) puts them back on sampled
batches. Slots no transition in the buffer refers to any more are reused; the bank grows if needed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase

from agents.rl.encoders import fingerprint_weights, unique_rows

CLOUD_ID = "cloud_id"


def _content_key(row: torch.Tensor) -> int:
    """Exact hash of a cloud row's bytes (a few per batch: cheap), equal rows give equal keys."""
    return hash(row.detach().contiguous().numpy().tobytes())


class CloudBank:
    """clouds: (capacity, C, P, 3) for the C cloud keys, in `cloud_keys` order."""

    def __init__(self, cloud_keys: Sequence[str], capacity: int = 256, seed: int = 0):
        self.cloud_keys = list(cloud_keys)
        self.capacity = capacity
        self.clouds: torch.Tensor | None = None
        self._slot_of_key: dict[int, int] = {}
        self._key_of_slot: dict[int, int] = {}
        self._seed = seed
        self._fingerprint: torch.Tensor | None = None

    @property
    def enabled(self) -> bool:
        return bool(self.cloud_keys)

    def __len__(self) -> int:
        return len(self._key_of_slot)

    def _ensure_storage(self, example: torch.Tensor) -> None:
        if self.clouds is None:
            self.clouds = example.new_zeros((self.capacity, *example.shape[1:]))
            gen = torch.Generator().manual_seed(self._seed)
            self._fingerprint = fingerprint_weights(example[0].numel(), gen)

    def _free_slots(self, referenced: torch.Tensor, count: int) -> list[int]:
        """`count` slots not referenced by the buffer, garbage-collecting and growing as needed."""
        in_use = set(referenced.unique().tolist()) if referenced.numel() else set()
        for slot in [s for s in self._key_of_slot if s not in in_use]:
            del self._slot_of_key[self._key_of_slot.pop(slot)]
        free = [s for s in range(self.capacity) if s not in self._key_of_slot]
        if len(free) < count:
            grow = max(self.capacity, count - len(free))
            assert self.clouds is not None
            self.clouds = torch.cat([self.clouds, self.clouds.new_zeros((grow, *self.clouds.shape[1:]))])
            free += list(range(self.capacity, self.capacity + grow))
            self.capacity += grow
        return free[:count]

    def compress(self, data: TensorDictBase, referenced: Callable[[], torch.Tensor]) -> TensorDictBase:
        """Transitions with the cloud keys (root and `next`) replaced by `cloud_id` (*B,).

        data: a flat batch (N,) of transitions; referenced(): the `cloud_id`s now in the buffer.
        """
        if not self.enabled:
            return data
        stacked = torch.stack([data.get(k) for k in self.cloud_keys], dim=1)  # (N, C, P, 3)
        self._ensure_storage(stacked)
        assert self._fingerprint is not None
        flat = stacked.flatten(1)
        grouped = unique_rows(flat, self._fingerprint)
        unique, inverse = grouped if grouped is not None else (flat, torch.arange(flat.shape[0]))
        keys = [_content_key(row) for row in unique]
        slots = [-1] * len(keys)
        new = []
        for i, k in enumerate(keys):
            s = self._slot_of_key.get(k)
            if s is not None and torch.equal(self.clouds[s].flatten(), unique[i]):
                slots[i] = s
            else:
                new.append(i)
        if new:
            for i, s in zip(new, self._free_slots(referenced(), len(new))):
                self.clouds[s] = unique[i].view(self.clouds.shape[1:])
                old = self._key_of_slot.get(s)
                if old is not None:
                    self._slot_of_key.pop(old, None)
                self._slot_of_key[keys[i]] = s
                self._key_of_slot[s] = keys[i]
                slots[i] = s
        out = data.exclude(*self.cloud_keys, *[("next", k) for k in self.cloud_keys])
        out.set(CLOUD_ID, torch.tensor(slots, dtype=torch.int64)[inverse])
        return out

    def decompress(self, batch: TensorDictBase) -> TensorDictBase:
        """Inverse of `compress` for a sampled batch: the same cloud tensors at the root and `next`."""
        if not self.enabled:
            return batch
        assert self.clouds is not None
        clouds = self.clouds[batch.get(CLOUD_ID)]
        for c, key in enumerate(self.cloud_keys):
            batch.set(key, clouds[:, c])
            batch.set(("next", key), clouds[:, c])
        return batch

    def state_dict(self) -> dict:
        slots = sorted(self._key_of_slot)
        return {"cloud_keys": self.cloud_keys, "capacity": self.capacity, "seed": self._seed,
                "slots": slots, "clouds": None if self.clouds is None else self.clouds[slots].clone()}

    def load_state_dict(self, state: dict) -> None:
        self.cloud_keys, self.capacity, self._seed = state["cloud_keys"], state["capacity"], state["seed"]
        self._slot_of_key.clear()
        self._key_of_slot.clear()
        self.clouds, self._fingerprint = None, None
        if state["clouds"] is None:
            return
        saved = state["clouds"]
        self._ensure_storage(saved.new_zeros((1, *saved.shape[1:])))
        assert self._fingerprint is not None and self.clouds is not None
        for s, cloud in zip(state["slots"], saved):
            self.clouds[s] = cloud
            k = _content_key(cloud.flatten())
            self._slot_of_key[k] = s
            self._key_of_slot[s] = k
