"""torchrl-style factories of the RL baselines: env, actor-critic, loss, collector, replay buffer.

Everything a run builds comes from a `TrainConfig` through these functions, so the trainer, the
benchmark and the tests assemble the same objects.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import torch
from tensordict.nn import InteractionType, TensorDictModule
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import Composite, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import (EnvBase, EnvCreator, ExcludeTransform, RewardSum, SerialEnv,
                          StepCounter, TransformedEnv)
from torchrl.envs.gym_like import BaseInfoDictReader
from torchrl.envs.libs.gym import GymWrapper
from torchrl.modules import ProbabilisticActor
from torchrl.modules.distributions import TanhNormal
from torchrl.objectives import SACLoss

from agents.rl.cloud_bank import CloudBank
from agents.rl.config import TrainConfig
from agents.rl.encoders import ActorNet, CriticNet, ObservationEncoder, is_cloud_shape
from agents.rl.multitask import UniformMultiTaskEnv
from agents.rl.soft_update import ForeachSoftUpdate
from agents.rl.tensor_module import TensorModule
from agents.rl.tqc_loss import FusedTQCLoss

SUCCESS_KEY = "success"
NON_POLICY_KEYS = ("episode_reward", "step_count", SUCCESS_KEY)
"""Keys in the observation spec that are bookkeeping (transforms, the info's success), not policy inputs."""


# ----------------------------------------------------------------------------------------- envs
def _make_gym_env(env_id: str, obs: str, split: str, asset_source: str, sim_backend: str | None,
                  num_envs: int = 1) -> gym.Env:
    kwargs: dict = dict(obs_mode=obs, split=split, asset_source=asset_source)
    if sim_backend is not None:
        kwargs["sim_backend"] = sim_backend
    if num_envs > 1:  # GPU-parallel: the simulator batches the envs (CPU batching is a SerialEnv)
        kwargs["num_envs"] = num_envs
    return gym.make(env_id, **kwargs)


def env_ids(cfg: TrainConfig) -> list[str]:
    """The Gymnasium ids a run trains on: `env.env_id`, one task, or all 17 (`env.task=all`)."""
    if cfg.env.env_id is not None:
        return [cfg.env.env_id]
    import aot_envs  # noqa: F401  (registers AOT/<Task>-v0)
    from aot_envs.tasks import TASKS, get_task

    if cfg.env.task == "all":
        return [t.env_id for t in TASKS]
    return [get_task(cfg.env.task).env_id]


def make_gym_env(cfg: TrainConfig, split: str) -> gym.Env:
    """One Gymnasium env of the run's representation on `split` (multi-task if several ids)."""
    ids = env_ids(cfg)
    make = functools.partial(_make_gym_env, obs=cfg.obs, split=split, asset_source=cfg.env.asset_source,
                             sim_backend=cfg.env.sim_backend,
                             num_envs=cfg.env.num_envs if cfg.env.sim_backend == "physx_cuda" else 1)
    if len(ids) == 1:
        return make(ids[0])
    return UniformMultiTaskEnv(ids, make)


def cloud_keys_of(spec: Composite) -> list[str]:
    """Observation keys holding point clouds `(P, 3)`, sorted (the encoder's fixed input order)."""
    return sorted(k for k, s in spec.items(True, True) if k not in NON_POLICY_KEYS and is_cloud_shape(s.shape))


def uses_clouds(cfg: TrainConfig) -> bool:
    """Whether the PointNet over the goal clouds is part of this run's networks."""
    mode = cfg.network.encode_clouds
    return mode == "always" or (mode == "raw_only" and cfg.obs == "raw")


class SuccessReader(BaseInfoDictReader):
    """Copies `info["success"]` (a bool, numpy or torch scalar; False when absent) into the tensordict."""

    def __init__(self):
        self._spec = Composite({SUCCESS_KEY: Unbounded(shape=(1,), dtype=torch.bool)}, shape=[])

    def __call__(self, info_dict, tensordict):
        value = info_dict.get(SUCCESS_KEY, False) if isinstance(info_dict, dict) else False
        tensordict.set(SUCCESS_KEY, torch.as_tensor(value, dtype=torch.bool).reshape(1))
        return tensordict

    @property
    def info_spec(self):
        return self._spec


def _torchrl_env(cfg: TrainConfig, split: str) -> EnvBase:
    base = GymWrapper(make_gym_env(cfg, split))
    base.set_info_dict_reader(SuccessReader())
    return base


def make_env(cfg: TrainConfig, split: str | None = None, seed: int | None = None) -> EnvBase:
    """The torchrl env of one collector worker: `num_envs` envs (SerialEnv on the CPU) + transforms.

    The clouds are excluded here when the run's networks do not read them (`uses_clouds`), so they
    never reach the replay buffer. With `sim_backend=physx_cuda`, ManiSkill batches `num_envs`
    inside one env instead.
    """
    split = split or cfg.env.train_split
    factory = functools.partial(_torchrl_env, cfg, split)
    if cfg.env.num_envs > 1 and cfg.env.sim_backend != "physx_cuda":
        env: EnvBase = SerialEnv(cfg.env.num_envs, EnvCreator(factory))
    else:
        env = factory()
    transforms = [StepCounter(), RewardSum()]
    clouds = cloud_keys_of(env.observation_spec_unbatched)
    if clouds and not uses_clouds(cfg):
        transforms.insert(0, ExcludeTransform(*clouds))
    env = TransformedEnv(env, transforms[0])
    for t in transforms[1:]:
        env.append_transform(t)
    if seed is not None:
        env.set_seed(seed)
    return env


# -------------------------------------------------------------------------------------- networks
def policy_keys(observation_spec: Composite) -> tuple[list[str], list[str]]:
    """(vector keys, cloud keys) the networks read from an unbatched observation spec, each sorted."""
    clouds = cloud_keys_of(observation_spec)
    vectors = sorted(k for k in observation_spec.keys(True, True) if k not in NON_POLICY_KEYS and k not in clouds)
    return vectors, clouds


def observation_keys(env: EnvBase) -> tuple[list[str], list[str]]:
    """(vector keys, cloud keys) of an env, as `policy_keys`."""
    return policy_keys(env.observation_spec_unbatched)


def make_actor_critic(cfg: TrainConfig, env: EnvBase) -> tuple[ProbabilisticActor, TensorDictModule]:
    """The actor and critic for an env's (unbatched) observation and action specs."""
    return make_actor_critic_from_specs(cfg, env.observation_spec_unbatched, env.action_spec_unbatched)


def make_actor_critic_from_specs(cfg: TrainConfig, observation_spec: Composite, action_spec
                                 ) -> tuple[ProbabilisticActor, TensorDictModule]:
    """A TanhNormal actor and one critic (the loss copies it into the ensemble), each with its own encoder.

    Both read `policy_keys(observation_spec)`; the critic outputs (*B, 1) for SAC and
    (*B, num_quantiles) for TQC.
    """
    vectors, clouds = policy_keys(observation_spec)
    in_keys = vectors + clouds
    action_dim = action_spec.shape[-1]

    def encoder(seed: int) -> ObservationEncoder:
        torch.manual_seed(seed)
        return ObservationEncoder(
            {k: tuple(observation_spec[k].shape) for k in vectors}, clouds,
            observation_spec[clouds[0]].shape[-2] if clouds else 0,
            cfg.network.vector_hidden, cfg.network.cloud_points, cfg.network.point_hidden)

    actor_net = ActorNet(encoder(cfg.seed), cfg.network.hidden, action_dim, cfg.network.scale_lb)
    actor = ProbabilisticActor(
        TensorModule(actor_net, in_keys=in_keys, out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=action_spec, distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        default_interaction_type=InteractionType.RANDOM, return_log_prob=False)
    out = 1 if cfg.algo == "sac" else cfg.loss.num_quantiles
    critic_net = CriticNet(encoder(cfg.seed + 1), cfg.network.hidden, action_dim, out)
    critic = TensorModule(critic_net, in_keys=[*in_keys, "action"], out_keys=["state_action_value"])
    return actor, critic


# ------------------------------------------------------------------------------------------ loss
def make_loss(cfg: TrainConfig, actor: ProbabilisticActor, critic: TensorDictModule
              ) -> tuple[SACLoss, ForeachSoftUpdate]:
    """torchrl's `SACLoss` (twin critics, L2) or `TQCLoss` (as `FusedTQCLoss`: the same loss with a
    sort-based critic-loss kernel), with a TD(0) target and Polyak updates (`SoftUpdate`'s, fused)."""
    # vmap over the critic ensemble is fastest for MLPs, but the cloud encoder's per-episode
    # deduplication needs data-dependent shapes, which vmap forbids: loop over critics then.
    common = dict(num_qvalue_nets=cfg.loss.critics(cfg.algo), alpha_init=cfg.loss.alpha_init,
                  deactivate_vmap=uses_clouds(cfg),
                  action_spec=actor.spec["action"] if "action" in actor.spec.keys() else actor.spec)
    if cfg.algo == "sac":
        loss = SACLoss(actor, critic, loss_function="l2", **common)
    elif cfg.algo == "tqc":
        loss = FusedTQCLoss(actor, critic, top_quantiles_to_drop_per_net=cfg.loss.top_quantiles_to_drop_per_net,
                            **common)
    else:
        raise ValueError(f"unknown algo {cfg.algo!r}; use sac or tqc")
    loss.make_value_estimator(gamma=cfg.loss.gamma)
    return loss, ForeachSoftUpdate(loss, tau=cfg.loss.target_update_tau)


def make_optimizer(cfg: TrainConfig, loss: SACLoss) -> torch.optim.Adam:
    """One Adam over actor, critics and temperature (one `step` per update).

    PyTorch's fused Adam kernel (the same update rule in one call; CPU and CUDA) halves the
    optimizer's time of a small-MLP update against the default per-parameter loop on the CPU.
    """
    groups = [{"params": list(loss.actor_network_params.values(True, True))},
              {"params": list(loss.qvalue_network_params.values(True, True))},
              {"params": [loss.log_alpha]}]
    fused = all(p.device.type in ("cpu", "cuda") for g in groups for p in g["params"])
    return torch.optim.Adam(groups, lr=cfg.optim.lr, fused=fused or None)


# ------------------------------------------------------------------------------------- collector
def make_collector(cfg: TrainConfig, policy: ProbabilisticActor, frames_done: int = 0,
                   env: EnvBase | None = None):
    """A torchrl collector: in-process for one worker, `MultiSyncCollector` over processes for more.

    `frames_done` (when resuming) shortens the random-action warm-up by what was already collected.
    `env`: an already-made training env to collect with in-process (an AOT env takes a while to make).
    """
    remaining = max(cfg.steps - frames_done, 1)
    init_random = max(cfg.collector.init_random_frames - frames_done, 0)
    frames = min(cfg.collector.frames_per_batch, remaining)
    # Collectors require total_frames to be a multiple of the batch; round up and stop the loop ourselves.
    total = -(-remaining // frames) * frames
    env_fn = functools.partial(make_env, cfg, cfg.env.train_split)
    common = dict(frames_per_batch=frames, total_frames=total, init_random_frames=init_random or None)
    if cfg.env.num_workers == 1:
        collector = Collector(env if env is not None else env_fn(), policy, **common)
    else:
        collector = MultiSyncCollector([EnvCreator(env_fn)] * cfg.env.num_workers, policy, **common)
    collector.set_seed(cfg.seed + frames_done)
    return collector


# --------------------------------------------------------------------------------- replay buffer
def make_replay_buffer(cfg: TrainConfig, cloud_keys: list[str]) -> tuple[TensorDictReplayBuffer, CloudBank]:
    """Uniform replay over `replay.size` transitions, with the clouds in a `CloudBank` (once per episode)."""
    bank = CloudBank(cloud_keys, seed=cfg.seed)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.replay.size), batch_size=cfg.optim.batch_size)
    if bank.enabled:
        buffer.append_transform(bank.decompress)
    return buffer, bank
