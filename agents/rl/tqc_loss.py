"""torchrl's `TQCLoss` with a sort-based quantile Huber critic loss: same value, no pairwise tensor.

torchrl 0.14.1 builds the pairwise (critic, batch, quantile, target atom) Huber loss from ~10
broadcast ops and lets autograd run ~15 more backwards: with 5 critics x 25 quantiles x 115 atoms
that is a 3.7M-element tensor per op, 70% of a TQC update on the CPU. Because the loss is a sum
over atoms, it needs, for each predicted quantile q, only the count, sum and sum of squares of the
atoms in each of the four pieces of the Huber loss (y < q - 1, q - 1 <= y < q, q <= y < q + 1,
y >= q + 1). `quantile_huber_loss` sorts the atoms once, takes prefix sums, and finds the piece
boundaries by binary search: O(N B Q log K) instead of O(N B Q K), in float64 (the squares are
expanded, so float32 would cancel), with the closed-form gradient saved for backward. Targets,
truncation, the actor and temperature losses are torchrl's own (inherited unchanged).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.objectives import TQCLoss


class _QuantileHuber(torch.autograd.Function):
    """loss (N, B) = mean over (i, j) of |tau_i - 1{y_j < q_i}| * huber_1(y_j - q_i)."""

    @staticmethod
    def forward(ctx, quantiles: Tensor, target: Tensor):  # (N, B, Q), (B, K) -> (N, B), (N, B)
        num_n, num_b, num_q = quantiles.shape
        num_k = target.shape[-1]
        f64 = torch.float64
        atoms = target.to(f64).sort(dim=-1).values  # (B, K); the loss is a sum over atoms, order-free
        zero = atoms.new_zeros(num_b, 1)
        sums = torch.cat([zero, atoms.cumsum(-1)], -1)  # (B, K + 1): sum of the k smallest atoms
        squares = torch.cat([zero, (atoms * atoms).cumsum(-1)], -1)
        q = quantiles.to(f64).permute(1, 0, 2).reshape(num_b, num_n * num_q)  # (B, N Q), critic-major

        def below(level: Tensor) -> tuple[Tensor, Tensor, Tensor]:
            """Count, sum and sum of squares of the atoms < level: (B, N Q) each."""
            k = torch.searchsorted(atoms, level)
            return k.to(f64), sums.gather(1, k), squares.gather(1, k)

        (n1, s1, ss1), (n2, s2, ss2), (n3, s3, ss3) = below(q - 1), below(q), below(q + 1)
        # Pieces (d = y - q): d < -1 | -1 <= d < 0 | 0 <= d < 1 | d >= 1, as (count, sum, sum of squares).
        c_far_lo, y_far_lo = n1, s1
        c_lo, y_lo, yy_lo = n2 - n1, s2 - s1, ss2 - ss1
        c_hi, y_hi, yy_hi = n3 - n2, s3 - s2, ss3 - ss2
        c_far_hi, y_far_hi = num_k - n3, sums[:, -1:] - s3

        def half_square(c: Tensor, y: Tensor, yy: Tensor) -> Tensor:  # sum of (y - q)^2 / 2
            return 0.5 * (yy - 2 * q * y + c * q * q)

        huber_lo = (c_far_lo * q - y_far_lo - 0.5 * c_far_lo) + half_square(c_lo, y_lo, yy_lo)  # atoms < q
        huber_hi = half_square(c_hi, y_hi, yy_hi) + (y_far_hi - c_far_hi * q - 0.5 * c_far_hi)  # atoms >= q
        tau = ((torch.arange(num_q, dtype=f64, device=q.device) + 0.5) / num_q).repeat(num_n)  # (N Q,)
        # |tau - 1{y < q}|: 1 - tau below q, tau above.
        loss = (1 - tau) * huber_lo + tau * huber_hi
        abs_error = (n2 * q - s2) + (sums[:, -1:] - s2 - (num_k - n2) * q)  # sum_j |y_j - q|
        # d loss / d q_i = -sum_j weight * clamp(y_j - q_i, -1, 1), per (i, j) pair.
        clamped = (1 - tau) * (-c_far_lo + y_lo - c_lo * q) + tau * (y_hi - c_hi * q + c_far_hi)

        def per_critic(x: Tensor) -> Tensor:  # (B, N Q) -> (N, B, Q)
            return x.reshape(num_b, num_n, num_q).permute(1, 0, 2)

        pairs = num_q * num_k
        ctx.save_for_backward((-per_critic(clamped) / pairs).to(quantiles.dtype))
        td_error = (per_critic(abs_error).sum(-1) / pairs).to(quantiles.dtype)
        ctx.mark_non_differentiable(td_error)
        return (per_critic(loss).sum(-1) / pairs).to(quantiles.dtype), td_error

    @staticmethod
    def backward(ctx, grad_loss: Tensor, grad_td: Tensor):
        (grad_q,) = ctx.saved_tensors
        return grad_q * grad_loss[..., None], None


def quantile_huber_loss(quantiles: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
    """Per-critic quantile Huber loss of predicted `quantiles` (N, B, Q) against target atoms (B, K).

    Returns (loss (N, B), mean absolute TD error (N, B)). No gradient flows into `target`.
    """
    return _QuantileHuber.apply(quantiles, target.detach())


class FusedTQCLoss(TQCLoss):
    """`torchrl.objectives.TQCLoss` whose critic loss uses `quantile_huber_loss` (the same values)."""

    def qvalue_v2_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, dict[str, Tensor]]:
        weights = self._maybe_get_priority_weight(tensordict)
        target_quantiles = self.compute_target(tensordict)
        critic_input = tensordict.select(*self.qvalue_network.in_keys, strict=False)
        critic_output = self._vmap_qnetworkN0(critic_input, self.qvalue_network_params)
        quantiles = critic_output.get(self.tensor_keys.state_action_value)
        if quantiles.ndim != 3 or target_quantiles.shape[:-1] != quantiles.shape[1:-1]:
            raise RuntimeError(f"expected critic quantiles (N, B, Q) and targets (B, K), got "
                               f"{tuple(quantiles.shape)} and {tuple(target_quantiles.shape)}")
        loss, td_error = quantile_huber_loss(quantiles, target_quantiles)
        loss_qvalue = self._reduce_loss(loss.sum(0), tensordict=tensordict, weights=weights)
        return loss_qvalue, {"td_error": td_error.max(0).values}
