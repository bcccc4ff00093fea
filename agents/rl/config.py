"""Configuration of an RL baseline run: tyro dataclasses nested by concern.

`TrainConfig` is what `train_rl.py` reads; every checkpoint and log saves it (`asdict`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal

Algo = Literal["sac", "tqc"]
ObsMode = Literal["raw", "raw_jp", "aot"]
ALGOS: tuple[str, ...] = ("sac", "tqc")
OBS_MODES: tuple[str, ...] = ("raw", "raw_jp", "aot")


@dataclass
class EnvConfig:
    task: str = "all"
    """A task name from `aot_envs.tasks` (e.g. `OpenDoor`), or `all`: one env that samples one of
    the 17 tasks uniformly at every reset."""
    env_id: str | None = None
    """A Gymnasium id to use instead of `AOT/<task>-v0` (`module:Id-v0` imports `module` first).
    Used for stand-in envs in tests; `task` is then ignored."""
    asset_source: str = "procedural"
    """`procedural` or `partnet_mobility`, passed to the AOT env."""
    train_split: str = "train"
    """Instances to train on."""
    eval_split: str = "test"
    """Held-out instances the periodic evaluation reports success on."""
    num_workers: int = 1
    """Collector processes. 1: collect in the training process; >1: torchrl `MultiSyncCollector`
    with one env per worker process."""
    num_envs: int = 1
    """Envs per worker. >1 on the CPU: a torchrl `SerialEnv`; with `sim_backend=physx_cuda`:
    ManiSkill's GPU-parallel simulation inside one env (see docs/rl.md)."""
    sim_backend: str | None = None
    """ManiSkill `sim_backend` passed to `gym.make` with `num_envs` (`physx_cuda`: GPU-parallel envs);
    None: the env's default. The suite's current `AOTGymEnv` is single-env `physx_cpu` only, so
    this needs a batched entry point first (docs/rl.md, "Scale-out")."""


@dataclass
class NetworkConfig:
    hidden: tuple[int, ...] = (256, 256)
    """Hidden sizes of the actor's and each critic's MLP head."""
    vector_hidden: tuple[int, ...] = (256,)
    """Hidden sizes of the MLP that embeds the concatenated vector observations."""
    encode_clouds: Literal["raw_only", "always", "never"] = "raw_only"
    """Where the PointNet encoder over the two goal clouds is used: only for `--obs raw` (the issue's
    design: `raw_jp` and `aot` are MLPs over their vectors and their clouds are dropped), always,
    or never."""
    cloud_points: int = 256
    """Points per cloud the PointNet sees (a fixed random subset of the env's cloud), for speed."""
    point_hidden: tuple[int, ...] = (64, 128)
    """Per-point layer widths of the PointNet; the last is the embedding size of one cloud."""
    scale_lb: float = 1e-4
    """Lower bound of the policy's standard deviation."""


@dataclass
class LossConfig:
    gamma: float = 0.99
    """Discount."""
    num_critics: int | None = None
    """Critic ensemble size; None: 2 for SAC, 5 for TQC."""
    num_quantiles: int = 25
    """TQC: quantiles per critic."""
    top_quantiles_to_drop_per_net: int = 2
    """TQC: atoms dropped per critic from the pooled target."""
    alpha_init: float = 1.0
    """Initial entropy temperature (learned towards target entropy -dim(action))."""
    target_update_tau: float = 0.005
    """Polyak factor of the target critics."""
    bootstrap_at_success: bool = True
    """Bootstrap the value target through the env's success terminations (ManiSkill's own SAC
    baseline does the same, `bootstrap_at_done="always"`). The envs end an episode at success; cut
    there, the return makes staying alive worth more than succeeding while the entropy bonus is
    positive: SAC on the stand-in env, ours and SB3's alike, solved it at 2k steps and lost it by 3k
    (docs/rl.md, Known issues)."""

    def critics(self, algo: str) -> int:
        return self.num_critics if self.num_critics is not None else (2 if algo == "sac" else 5)


@dataclass
class OptimConfig:
    lr: float = 3e-4
    """Adam learning rate of actor, critics and temperature."""
    batch_size: int = 256
    """Transitions per update."""
    utd_ratio: float = 1.0
    """Gradient updates per collected env step."""
    torch_threads: int = 1
    """`torch.set_num_threads`; 0: all cores this process may use. 1 by default: 256-wide MLPs on
    batch 256 gain little from intra-op threads, and on a shared or oversubscribed CPU extra threads
    spin-wait (measured 37x slower with 2 threads on a loaded 2-core machine, see docs/rl.md)."""


@dataclass
class CollectorConfig:
    frames_per_batch: int = 100
    """Env steps per collected batch (summed over workers and envs)."""
    init_random_frames: int = 1000
    """Uniformly random actions for this many first steps; no updates before."""


@dataclass
class ReplayConfig:
    size: int = 200_000
    """Transitions kept. Clouds are stored once per episode (see `agents.rl.cloud_bank`)."""


@dataclass
class EvalConfig:
    every: int = 5_000
    """Evaluate every this many env steps (and at the end); 0: only at the end."""
    episodes: int = 10
    """Episodes per evaluation, deterministic policy, on `env.eval_split`."""


@dataclass
class LogConfig:
    root: str = "runs"
    """Run folders go under here: `<root>/<run name>/` with `log.jsonl`, `checkpoint.pt`, `config.json`."""
    every: int = 1_000
    """Write a `train/` record every this many env steps."""
    checkpoint_every: int = 10_000
    """Write the checkpoint every this many env steps (and at the end)."""
    tensorboard: bool = True
    """Also write TensorBoard scalars if `tensorboard` is importable (silently off otherwise)."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""


@dataclass
class TrainConfig:
    """Train a SAC or TQC baseline: `python train_rl.py --algo tqc --obs raw_jp --steps 100000 --seed 0`."""

    algo: Algo = "sac"
    """`sac` or `tqc`."""
    obs: ObsMode = "raw_jp"
    """State representation: `raw` (goal clouds), `raw_jp` (plus joint spec and part pose), `aot`."""
    steps: int = 100_000
    """Total env steps to collect."""
    seed: int = 0
    """Seeds torch, numpy and the envs."""
    resume: str | None = None
    """Run folder (or its `checkpoint.pt`) to continue; `steps` is the new total."""
    run_name: str | None = None
    """Override the run name `{algo}__{obs}__{seed}__{time}`."""
    env: EnvConfig = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    log: LogConfig = field(default_factory=LogConfig)

    def validate(self) -> "TrainConfig":
        """Clear errors for values tyro's types cannot rule out (and for configs built in code)."""
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; use one of {', '.join(ALGOS)} (--algo)")
        if self.obs not in OBS_MODES:
            raise ValueError(f"unknown obs {self.obs!r}; use one of {', '.join(OBS_MODES)} (--obs)")
        if self.steps <= 0:
            raise ValueError(f"--steps must be positive, got {self.steps}")
        if self.env.num_workers < 1 or self.env.num_envs < 1:
            raise ValueError("--env.num-workers and --env.num-envs must be >= 1")
        if self.log.every < 1 or self.log.checkpoint_every < 1 or self.eval.every < 0:
            raise ValueError("--log.every and --log.checkpoint-every must be >= 1, --eval.every >= 0 "
                             f"(got {self.log.every}, {self.log.checkpoint_every}, {self.eval.every})")
        if self.algo == "tqc":
            drop = self.loss.top_quantiles_to_drop_per_net
            if not 0 <= drop < self.loss.num_quantiles:
                raise ValueError(
                    f"--loss.top-quantiles-to-drop-per-net must be in [0, {self.loss.num_quantiles}), got {drop}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """Inverse of `to_dict` (checkpoints store the config as a dict)."""
        kwargs = {}
        for k, v in d.items():
            sub = _SECTIONS.get(k)
            kwargs[k] = sub(**{sk: tuple(sv) if isinstance(sv, list) else sv for sk, sv in v.items()}) \
                if sub is not None else v
        return cls(**kwargs)


_SECTIONS = {"env": EnvConfig, "network": NetworkConfig, "loss": LossConfig, "optim": OptimConfig,
             "collector": CollectorConfig, "replay": ReplayConfig, "eval": EvalConfig, "log": LogConfig}
