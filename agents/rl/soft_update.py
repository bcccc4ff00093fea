"""`ForeachSoftUpdate`: torchrl's Polyak target update as one fused `torch._foreach_lerp_`.

torchrl's `SoftUpdate.step` walks its source/target tensordicts and lerps them through
`TensorDict.data`, about 0.6 ms of Python per step for a 3-layer critic ensemble on the CPU, five
times the arithmetic. This subclass keeps everything `SoftUpdate` sets up (which parameters have
targets, the initial copy, the `tau`/`eps` checks, its state dict) and replaces only the loop.
"""

from __future__ import annotations

import torch
from torchrl.objectives import SoftUpdate


class ForeachSoftUpdate(SoftUpdate):
    """`SoftUpdate` whose `step` is `target <- target + (1 - eps) * (source - target)` in one call."""

    def _pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """(sources, targets), matched by key: the parameters `SoftUpdate.init_` found distinct."""
        sources, targets = [], []
        for key, source in self._sources.items(True, True):
            key = key if isinstance(key, tuple) else (key,)
            target = self._targets.get(("target_" + key[0], *key[1:]))
            if target.requires_grad:
                raise RuntimeError("the target parameter is part of a graph.")
            sources.append(source.data)
            targets.append(target.data)
        return sources, targets

    @torch.no_grad()
    def step(self) -> None:
        if not self.initialized:
            return super().step()  # raises torchrl's "must be initialized" error
        for name in self._target_names:  # as SoftUpdate: touch the loss's target properties
            getattr(self.loss_module, name)
        sources, targets = self._pairs()
        torch._foreach_lerp_(targets, sources, 1 - self.eps)
