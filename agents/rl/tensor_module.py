"""`TensorModule`: a `TensorDictModule` that writes its plain-tensor outputs straight into the tensordict.

tensordict 0.14's `TensorDictModule` passes every output through `TensorDict.from_any`, which, for
anything that is not already a tensordict, asks `importlib.util.find_spec("pandas")` before giving
the object back. Without pandas installed that is a search of `sys.path` on every call: about 0.3 ms,
seven times per SAC update (actor and critic calls), some 10% of a small-MLP update on the CPU.
The actor's and critic's networks return tensors only, so they are stored as they are; any other
output takes tensordict's own path.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule


class TensorModule(TensorDictModule):
    """`TensorDictModule` with the same keys, semantics and state dict; only the output write differs."""

    def _write_to_tensordict(self, tensordict: TensorDictBase, tensors: Sequence[torch.Tensor],
                             tensordict_out: TensorDictBase | None = None,
                             out_keys: Iterable[NestedKey] | None = None) -> TensorDictBase:
        out_keys = list(self.out_keys_source if out_keys is None else out_keys)
        if len(out_keys) != len(tensors) or not all(isinstance(t, torch.Tensor) for t in tensors):
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)  # its errors
        if tensordict_out is None:  # as TensorDictModule: in place only when asked
            if self.inplace is True:
                tensordict_out = tensordict
            else:
                tensordict_out = tensordict.empty() if self.inplace == "empty" else TensorDict()
        for key, tensor in zip(out_keys, tensors):
            if key != "_":
                tensordict_out.set(key, tensor)
        return tensordict_out
