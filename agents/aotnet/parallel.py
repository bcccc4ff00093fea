"""Two independent computations of the perception pipeline side by side, in two threads.

Perception runs one torch thread (`perceive.PERCEPTION_THREADS`), and most of its stages come in
independent pairs: the two clouds' sides of segmentation, the kinematic net's two encoder passes,
the joint fit's two templates and a backward fit's two view fits. Each runs the same arithmetic in
either thread, so results are the same bit for bit; what a pair gains is bounded by the GIL (small
torch ops and k-d queries hold it between their kernels) and by a free core. Session 37, on the
table's 85 dumped perceptions (docs/aotnet.md, "Where perception time goes"): the four pairs took
the median call 0.195 -> 0.158 s with a core free, and left it as it was beside a busy process.
(A worker thread runs torch's intra-op setting too: `perceive`'s one thread holds in both.)
"""
from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import torch

T, U = TypeVar("T"), TypeVar("U")

PARALLEL = True
"""Whether `both` runs its second computation in another thread (False: one after the other)."""


def both(first: Callable[[], T], second: Callable[[], U]) -> tuple[T, U]:
    """(first(), second()), second in another thread where `PARALLEL`, under the caller's grad mode
    (torch keeps it per thread, and a new thread starts with gradients on)."""
    if not PARALLEL:
        return first(), second()
    grad = torch.is_grad_enabled()

    def run_second() -> U:
        with torch.set_grad_enabled(grad):
            return second()

    # A pool per call (~0.1 ms): a module-level one would hang in a process forked after its first use.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="aotnet-pair") as pool:
        later = pool.submit(run_second)
        return first(), later.result()
