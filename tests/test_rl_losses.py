"""Loss sanity of the SAC/TQC baselines, with numbers worked out by hand (torchrl's test style).

Critics are constant (or linear in the action), the temperature is fixed and tiny, so every
Bellman target is known in closed form. The losses are the ones `agents.rl.factories.make_loss`
builds, i.e. torchrl's `SACLoss` (L2) and `TQCLoss`.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor
from torchrl.modules.distributions import TanhNormal

from agents.rl.config import LossConfig, TrainConfig
from agents.rl.factories import make_loss

OBS, ACT, BATCH = 3, 2, 8
TINY_ALPHA = 1e-9  # fixed temperature: alpha * log_prob is ~1e-8, below every tolerance


class Critic(nn.Module):
    """Q(s, a) = values + slope * sum(a): constant per output when slope is 0. -> (B, len(values))."""

    def __init__(self, values, slope: float = 0.0):
        super().__init__()
        self.values = nn.Parameter(torch.tensor(values, dtype=torch.float32))
        self.slope = nn.Parameter(torch.tensor(slope))

    def forward(self, obs, action):
        return self.values.expand(*obs.shape[:-1], -1) + self.slope * action.sum(-1, keepdim=True)


def actor():
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, (ACT,))
    net = nn.Sequential(nn.Linear(OBS, 2 * ACT), NormalParamExtractor())
    return ProbabilisticActor(TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
                              in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal,
                              default_interaction_type=InteractionType.RANDOM)


def batch(reward: float, done_first_half: bool = False) -> TensorDict:
    done = torch.zeros(BATCH, 1, dtype=torch.bool)
    if done_first_half:
        done[: BATCH // 2] = True
    return TensorDict({
        "observation": torch.randn(BATCH, OBS),
        "action": torch.rand(BATCH, ACT) * 2 - 1,
        "next": {"observation": torch.randn(BATCH, OBS), "reward": torch.full((BATCH, 1), reward),
                 "done": done.clone(), "terminated": done.clone()},
    }, [BATCH])


def loss_for(algo: str, critic_values, gamma: float, num_critics: int, drop: int = 0, slope: float = 0.0):
    cfg = TrainConfig(algo=algo, loss=LossConfig(gamma=gamma, num_critics=num_critics,
                                                 top_quantiles_to_drop_per_net=drop, alpha_init=TINY_ALPHA))
    critic = TensorDictModule(Critic(critic_values, slope), in_keys=["observation", "action"],
                              out_keys=["state_action_value"])
    loss, _ = make_loss(cfg, actor(), critic)
    loss.log_alpha.requires_grad_(False)  # fixed temperature for known numbers
    # torchrl re-initializes each copy of an ensemble (and its targets): pin every critic's values.
    with torch.no_grad():
        for params in (loss.qvalue_network_params, loss.target_qvalue_network_params):
            params["module", "values"].data.copy_(torch.tensor(critic_values).expand(num_critics, -1))
            params["module", "slope"].data.fill_(slope)
    return loss


def test_sac_critic_loss_constant_critic_known_target():
    # Q = 2 everywhere, r = 1, gamma = 0.5: target = 1 + 0.5 * 2 = 2 (error 0) where not done,
    # and 1 (error 1) where done. L2 per critic = mean(err^2) = 0.5; summed over 2 critics = 1.0.
    loss = loss_for("sac", [2.0], gamma=0.5, num_critics=2)
    out = loss(batch(reward=1.0, done_first_half=True))
    assert out["loss_qvalue"].item() == pytest.approx(1.0, abs=1e-5)


def test_sac_critic_loss_zero_when_target_matches():
    # r = 1, gamma = 0.5, Q = 2: Q = r + gamma * Q exactly, so the critic loss vanishes.
    loss = loss_for("sac", [2.0], gamma=0.5, num_critics=2)
    assert loss(batch(reward=1.0))["loss_qvalue"].item() == pytest.approx(0.0, abs=1e-5)


def test_bootstrap_through_terminations_restores_the_target_at_success():
    # The batch of the first test with its terminations cleared: every target is 1 + 0.5 * 2 = 2 = Q.
    from agents.rl.trainer import bootstrap_through_terminations

    loss = loss_for("sac", [2.0], gamma=0.5, num_critics=2)
    data = bootstrap_through_terminations(batch(reward=1.0, done_first_half=True))
    assert data["next", "done"][: BATCH // 2].all() and not data["next", "terminated"].any()
    assert loss(data)["loss_qvalue"].item() == pytest.approx(0.0, abs=1e-5)


def test_sac_actor_loss_is_minus_min_critic():
    # Critic ensemble [3, 5] (different per critic via a list): actor loss = alpha*logp - min = -3.
    cfg = TrainConfig(algo="sac", loss=LossConfig(alpha_init=TINY_ALPHA, num_critics=2))
    critics = [TensorDictModule(Critic([v]), in_keys=["observation", "action"], out_keys=["state_action_value"])
               for v in (3.0, 5.0)]
    loss, _ = make_loss(cfg, actor(), critics)  # type: ignore[arg-type]
    loss_actor, _ = loss.actor_loss(batch(reward=0.0))
    assert loss_actor.item() == pytest.approx(-3.0, abs=1e-5)


def test_tqc_critic_loss_hand_computed():
    # 2 critics x 3 quantiles, each predicting [0, 1, 2]; r = 0, gamma = 1; drop 1 per critic.
    # Pooled target atoms [0,0,1,1,2,2] minus the top 2 -> y = [0,0,1,1]. Quantile fractions
    # tau = [1/6, 1/2, 5/6]. Sum over (i, j) of |tau_i - 1{y_j < q_i}| * huber(y_j - q_i):
    #   q=0: 1/6 * (0+0+.5+.5) = 1/6;  q=1: 1/2 * (.5+.5) = 1/2;  q=2: 1/6 * (1.5+1.5+.5+.5) = 2/3
    # -> 4/3 over 12 pairs = 1/9 per critic, 2/9 for both.
    loss = loss_for("tqc", [0.0, 1.0, 2.0], gamma=1.0, num_critics=2, drop=1)
    out = loss(batch(reward=0.0))
    assert out["loss_qvalue"].item() == pytest.approx(2.0 / 9.0, abs=1e-5)


def test_tqc_target_drops_top_atoms_and_adds_reward():
    # Same critics; r = 10, gamma = 0.5: targets = 10 + 0.5 * [0,0,1,1] = [10, 10, 10.5, 10.5];
    # where done, the target is the reward alone.
    loss = loss_for("tqc", [0.0, 1.0, 2.0], gamma=0.5, num_critics=2, drop=1)
    data = batch(reward=10.0, done_first_half=True)
    target = loss.compute_target(data)
    assert target.shape == (BATCH, 4)
    expected_live = torch.tensor([10.0, 10.0, 10.5, 10.5])
    torch.testing.assert_close(target[BATCH // 2:], expected_live.expand(BATCH // 2, 4), atol=1e-5, rtol=0)
    torch.testing.assert_close(target[: BATCH // 2], torch.full((BATCH // 2, 4), 10.0), atol=1e-5, rtol=0)


def test_tqc_actor_loss_uses_whole_mixture():
    # Actor loss = alpha*logp - mean over all critics' quantiles = -(0+1+2)/3 = -1 (no truncation).
    loss = loss_for("tqc", [0.0, 1.0, 2.0], gamma=1.0, num_critics=2, drop=1)
    loss_actor, _ = loss.actor_loss(batch(reward=0.0))
    assert loss_actor.item() == pytest.approx(-1.0, abs=1e-5)


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_actor_loss_sends_no_gradient_to_critics(algo):
    # The critic depends on the action (slope 1), so a gradient path exists: torchrl must cut it.
    values = [1.0] if algo == "sac" else [0.0, 1.0, 2.0]
    loss = loss_for(algo, values, gamma=0.9, num_critics=2, drop=1, slope=1.0)
    loss_actor, _ = loss.actor_loss(batch(reward=0.0))
    loss_actor.backward()
    critic_grads = [p.grad for p in loss.qvalue_network_params.values(True, True)]
    assert all(g is None or torch.count_nonzero(g) == 0 for g in critic_grads)
    actor_grads = [p.grad for p in loss.actor_network_params.values(True, True)]
    assert any(g is not None and torch.count_nonzero(g) > 0 for g in actor_grads)


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_critic_loss_sends_no_gradient_to_actor(algo):
    values = [1.0] if algo == "sac" else [0.0, 1.0, 2.0]
    loss = loss_for(algo, values, gamma=0.9, num_critics=2, drop=1, slope=1.0)
    out = loss(batch(reward=1.0))
    out["loss_qvalue"].backward()
    actor_grads = [p.grad for p in loss.actor_network_params.values(True, True)]
    assert all(g is None or torch.count_nonzero(g) == 0 for g in actor_grads)
    critic_grads = [p.grad for p in loss.qvalue_network_params.values(True, True)]
    assert any(g is not None and torch.count_nonzero(g) > 0 for g in critic_grads)


def test_fused_tqc_loss_equals_torchrl_tqc_loss_values_and_gradients():
    # FusedTQCLoss only replaces the pairwise Huber kernel: same loss and same critic gradients
    # as torchrl's TQCLoss on real MLP critics (float64, so differences are rounding only).
    from torchrl.objectives import TQCLoss

    from agents.rl.tqc_loss import FusedTQCLoss

    torch.set_default_dtype(torch.float64)
    try:
        torch.manual_seed(1)
        net = nn.Sequential(nn.Linear(OBS + ACT, 16), nn.ReLU(), nn.Linear(16, 6))
        data = batch(reward=0.3, done_first_half=True).apply(lambda x: x.double() if x.is_floating_point() else x)
        results = []
        for cls in (TQCLoss, FusedTQCLoss):
            wrapped = TensorDictModule(_Cat(net), in_keys=["observation", "action"], out_keys=["state_action_value"])
            torch.manual_seed(3)  # torchrl re-initializes the ensemble copies: identically for both
            loss = cls(actor().double(), wrapped, num_qvalue_nets=3, top_quantiles_to_drop_per_net=1)
            loss.make_value_estimator(gamma=0.9)
            torch.manual_seed(7)  # same next-action samples in both targets
            value, _ = loss.qvalue_v2_loss(data.clone())
            grads = torch.autograd.grad(value, list(loss.qvalue_network_params.values(True, True)))
            results.append((value, grads))
        torch.testing.assert_close(results[0][0], results[1][0], rtol=1e-12, atol=1e-12)
        for g0, g1 in zip(results[0][1], results[1][1]):
            torch.testing.assert_close(g0, g1, rtol=1e-10, atol=1e-12)
    finally:
        torch.set_default_dtype(torch.float32)


class _Cat(nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, obs, action):
        return self.net(torch.cat([obs, action], -1))


def _pairwise_quantile_huber(quantiles, target):
    """The definition, pair by pair: (N, B, Q), (B, K) -> loss (N, B), mean |TD| (N, B)."""
    num_q = quantiles.shape[-1]
    tau = (torch.arange(num_q, dtype=quantiles.dtype) + 0.5) / num_q
    delta = target[None, :, None, :] - quantiles[..., :, None]  # (N, B, Q, K)
    huber = torch.where(delta.abs() <= 1, 0.5 * delta ** 2, delta.abs() - 0.5)
    weight = (tau[:, None] - (delta < 0).to(delta.dtype)).abs()
    return (weight * huber).mean(dim=(-1, -2)), delta.abs().mean(dim=(-1, -2))


def test_sorted_quantile_huber_equals_the_pairwise_definition_with_ties_and_kinks():
    # The prefix-sum kernel must agree with the pair-by-pair loss, its gradient and the TD error,
    # also where atoms tie with quantiles (the 1{y < q} step) or sit on the Huber kink |y - q| = 1.
    from agents.rl.tqc_loss import quantile_huber_loss

    gen = torch.Generator().manual_seed(0)
    quantiles = (torch.randn(3, 6, 5, generator=gen, dtype=torch.float64) * 2).requires_grad_(True)
    target = torch.randn(6, 7, generator=gen, dtype=torch.float64) * 2
    with torch.no_grad():
        target[0, :3] = quantiles[0, 0, 0]  # ties
        target[1, :2] = quantiles[1, 1, 2] + 1.0  # kink above
        target[1, 2:4] = quantiles[2, 1, 3] - 1.0  # kink below
        target[2] = target[2, 0]  # one repeated atom
    loss, td = quantile_huber_loss(quantiles, target)
    (grad,) = torch.autograd.grad(loss.sum(), quantiles)
    ref_loss, ref_td = _pairwise_quantile_huber(quantiles, target)
    (ref_grad,) = torch.autograd.grad(ref_loss.sum(), quantiles)
    torch.testing.assert_close(loss, ref_loss, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(td, ref_td, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(grad, ref_grad, rtol=1e-10, atol=1e-12)


def test_foreach_soft_update_equals_torchrl_soft_update():
    from torchrl.objectives import SoftUpdate

    from agents.rl.soft_update import ForeachSoftUpdate

    results = []
    for updater_cls in (SoftUpdate, ForeachSoftUpdate):
        loss = loss_for("sac", [1.0], gamma=0.9, num_critics=2, slope=0.5)
        updater = updater_cls(loss, tau=0.25)
        with torch.no_grad():  # move the sources away from their targets
            for p in loss.qvalue_network_params.values(True, True):
                p.add_(torch.arange(p.numel(), dtype=p.dtype).reshape(p.shape) + 1.0)
        updater.step()
        updater.step()
        results.append(loss.target_qvalue_network_params.clone())
    # target <- target + 0.25 (source - target), twice.
    torch.testing.assert_close(results[0], results[1], rtol=0, atol=1e-6)
    # The two critics' values (1) were moved by 1 and 2: their targets went 1 - 0.75^2 of the way.
    expected = 1.0 + (1 - 0.75 ** 2) * torch.tensor([[1.0], [2.0]])
    torch.testing.assert_close(results[1]["module", "values"], expected, rtol=0, atol=1e-6)
