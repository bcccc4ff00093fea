"""The one evaluation loop: every policy, the same instances, the same seeds.

A policy is anything that satisfies the `Agent` protocol. The evaluator knows policies only by
name through `POLICIES`, which maps a name to the observation mode it needs and a factory given as a
string (`"module:callable"`), so that importing this module imports no policy code.

Flow: `plan_jobs` lists (policy, instance, seed) jobs -> `run_jobs` runs them in worker processes
-> `summarize` turns the per-episode rows into per-policy success rates with 95% intervals.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import multiprocessing as mp
import sys
import time
import traceback
from collections import OrderedDict, defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from aot_envs.tasks import OPEN_ANY_PART, TASKS, get_task

RL_ALGOS = ("sac", "tqc")
RL_OBS = ("raw", "raw_jp", "aot")
GRASP_ON_PART_M = 0.02
"""A grasp lies on the true moving part when its point is within this of the part's surface."""
CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "results" / "checkpoints"


class Agent(Protocol):
    """What the evaluator needs of a policy.

    A policy with `privileged = True` (the oracle, the paper's Human row) is also handed the env
    at reset, to read ground truth; every other policy sees only observations and info.
    An optional `episode_metrics() -> dict` is merged into the episode's row.
    """

    def reset(self, obs: dict, info: dict) -> None:
        """Start an episode from the env's first observation and info."""

    def act(self, obs: dict, info: dict) -> np.ndarray:
        """The action for the current observation (the env's action space)."""


@dataclass(frozen=True)
class PolicySpec:
    name: str
    obs_mode: str
    """The env observation mode the policy consumes."""
    factory: str
    """`module:callable`; called as `callable(**kwargs)` and returns an Agent."""
    kwargs: tuple[tuple[str, Any], ...] = ()
    checkpoint: Path | None = None
    """File the policy loads; missing -> the policy is 'not trained'."""
    train_command: str | None = None
    """The command that produces `checkpoint`."""
    requires: tuple[str, str] | None = None
    """(module, install hint) of an optional dependency the policy needs."""

    def missing_requirement(self) -> str | None:
        """The optional dependency the policy needs and this environment lacks, as a reason, or None."""
        if self.requires is not None and importlib.util.find_spec(self.requires[0]) is None:
            return f"needs {self.requires[0]} (`{self.requires[1]}`)"
        return None

    def unavailable_reason(self) -> str | None:
        """Why the policy cannot run here (an optional dependency, or its checkpoint is missing), or None."""
        if (missing := self.missing_requirement()) is not None:
            return missing
        if self.checkpoint is not None and not self.checkpoint.exists():
            return f"not trained (`{self.train_command}`)"
        return None

    def available(self) -> bool:
        return self.unavailable_reason() is None

    def training_budget(self) -> dict | None:
        """What training the checkpoint had (`frames`, `updates`, `wall_s`, `command`...), from the JSON
        written beside it (`agents.rl.policy.export_policy`, `agents.rl.sb3_reference`); None if none."""
        if self.checkpoint is None or not self.checkpoint.with_suffix(".json").exists():
            return None
        return json.loads(self.checkpoint.with_suffix(".json").read_text())

    def make(self) -> Agent:
        module, attr = self.factory.split(":")
        return getattr(importlib.import_module(module), attr)(**dict(self.kwargs))


def _rl_spec(algo: str, obs: str) -> PolicySpec:
    ckpt = CHECKPOINT_DIR / "rl" / f"{algo}__{obs}.pt"
    return PolicySpec(
        name=f"{algo}/{obs}",
        obs_mode=obs,
        factory="agents.rl.policy:load_policy",
        kwargs=(("checkpoint", ckpt),),
        checkpoint=ckpt,
        train_command=f"python train_rl.py --algo {algo} --obs {obs}",
    )


POLICIES: dict[str, PolicySpec] = {
    "oracle": PolicySpec("oracle", "aot_gt", "agents.oracle:OracleAgent"),
    # AOTNet runs its perception on the goal clouds itself (it needs the segmentation as well as the
    # AOT vector), so it reads the raw mode rather than having the env compute the vector too.
    "aotnet": PolicySpec("aotnet", "raw", "agents.aotnet.policy:AOTNetAgent"),
    **{f"{a}/{o}": _rl_spec(a, o) for a in RL_ALGOS for o in RL_OBS},
    # The ecosystem cross-check (issue: SB3's own SAC on raw_jp, same budget as ours).
    "sb3-sac/raw_jp": PolicySpec(
        "sb3-sac/raw_jp", "raw_jp", "agents.rl.sb3_reference:SB3Agent",
        kwargs=(("checkpoint", CHECKPOINT_DIR / "rl" / "sb3-sac__raw_jp.zip"),),
        checkpoint=CHECKPOINT_DIR / "rl" / "sb3-sac__raw_jp.zip",
        train_command="python -m agents.rl.sb3_reference", requires=("stable_baselines3", "pip install -e '.[sb3]'")),
}
TABLE_POLICIES = tuple(POLICIES)

# The paper's average success over 17 tasks (653 PartNet-Mobility objects), in percent.
PAPER_AVG = {
    "oracle": 97.5, "aotnet": 63.7,
    "sac/raw": 19.6, "sac/raw_jp": 41.5, "sac/aot": 34.3,
    "tqc/raw": 22.6, "tqc/raw_jp": 46.4, "tqc/aot": 39.0,
}


def resolve_policies(names: list[str] | str) -> list[PolicySpec]:
    """Policy specs by name (`all` = every policy); unknown names raise ValueError."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    if names == ["all"]:
        return list(POLICIES.values())
    unknown = [n for n in names if n not in POLICIES]
    if unknown:
        raise ValueError(f"unknown policy {unknown}; valid policies: {', '.join(POLICIES)} (or 'all')")
    return [POLICIES[n] for n in names]


def resolve_tasks(names: list[str] | str) -> list[str]:
    """Task names (`all` = the 17 tasks); accepts `OpenDoor`, `OpenDoor-v0` or `AOT/OpenDoor-v0`."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    if names == ["all"]:
        return [t.name for t in TASKS]
    out = []
    for n in names:
        try:
            out.append(get_task(n).name)
        except KeyError as e:
            raise ValueError(e.args[0]) from None
    return out


@dataclass(frozen=True)
class Job:
    """One episode to run."""

    policy: str
    task: str
    """Task the episode runs under (`OpenAnyPart` for novel categories)."""
    category: str
    object_id: str
    joint: str
    seed: int


def plan_jobs(
    policies: list[PolicySpec],
    tasks: list[str],
    instances_by_task: dict[str, list],
    episodes: int,
    seed: int,
) -> list[Job]:
    """The same instances and seeds for every policy.

    Per task, the first `episodes` instances in key order (cycling if there are fewer) get seeds
    `seed, seed + 1, ...`; every policy runs exactly these (instance, seed) pairs.
    """
    jobs = []
    for task in tasks:
        insts = sorted(instances_by_task.get(task, []), key=lambda i: i.key)
        if not insts:
            continue
        n = episodes if episodes > 0 else len(insts)
        for k in range(n):
            inst = insts[k % len(insts)]
            for p in policies:
                jobs.append(Job(p.name, task, inst.category, inst.object_id, inst.joint, seed + k))
    return jobs


# ----------------------------------------------------------------------------- episode runner


@dataclass(frozen=True)
class EnvSettings:
    asset_source: str = "procedural"
    dataset_dir: str | None = None
    split: str = "test"
    record_dir: str | None = None
    num_points: int | None = None
    """Points per goal cloud (the env's `num_points`); None: the env's default."""


def make_suite_env(task: str, obs_mode: str, settings: EnvSettings):
    import gymnasium as gym

    import aot_envs  # noqa: F401  (registers the AOT/ ids)

    kwargs = dict(obs_mode=obs_mode, asset_source=settings.asset_source, split=settings.split)
    if settings.dataset_dir:
        kwargs["dataset_dir"] = settings.dataset_dir
    if settings.record_dir:
        kwargs["render_mode"] = "rgb_array"
    if settings.num_points is not None:
        kwargs["num_points"] = settings.num_points
    return gym.make(get_task(task).env_id, **kwargs)


def write_video(frames: list[np.ndarray], path: Path, fps: int = 20) -> None:
    """Frames (H, W, 3) uint8 -> an mp4 (imageio's bundled ffmpeg; gymnasium's recorder needs moviepy)."""
    import imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, frames, fps=fps, macro_block_size=1)


def run_episode(env, agent: Agent, job: Job, record_dir: str | None = None) -> dict:
    """Run one episode; returns its row for the results JSON.

    An exception raised by the agent ends the episode as a failure whose row carries the `error`
    (and the traceback goes to stderr), so one bad instance never loses a whole table; `_Worker`
    does the same for errors of the env, prefixed `env:`. Both are bugs to fix, listed in the JSON.
    """
    t0 = time.perf_counter()
    # A freshly built scene (~0.3 s): PhysX keeps contact state across a reset's teleports, so an
    # episode in a reused scene depended on the one before it (an oracle switch episode opened to
    # 0.848 fresh, 0.813 after another), and so on which jobs a worker happened to run first.
    obs, info = env.reset(seed=job.seed, options={"object_id": job.object_id, "joint": job.joint,
                                                  "reconfigure": True})
    success, best_open, steps = bool(info.get("success", False)), float(info["open_fraction"]), 0
    error = None
    frames = [env.render()] if record_dir else []
    estimate_errors: dict = {}
    try:
        if getattr(agent, "privileged", False):
            agent.reset(obs, info, env=env)
        else:
            agent.reset(obs, info)
        estimate_errors = _estimate_errors(env, agent)  # now: the part moves during the episode
        done = False
        while not done:
            action = agent.act(obs, info)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            if record_dir:
                frames.append(env.render())
            success = success or bool(info["success"])
            best_open = max(best_open, float(info["open_fraction"]))
            done = terminated or truncated
    except Exception as e:  # noqa: BLE001 - the agent's failure is recorded, not fatal
        error = f"{type(e).__name__}: {e}"
        print(f"episode {job} failed in the agent:\n{traceback.format_exc()}", file=sys.stderr)
    if record_dir:
        name = f"{job.policy.replace('/', '-')}__{job.task}__{job.object_id}__{job.joint}__{job.seed}.mp4"
        write_video(frames, Path(record_dir) / name)
    row = asdict(job) | {
        "success": success and error is None,
        "open_fraction": float(info["open_fraction"]),
        "max_open_fraction": best_open,
        "steps": steps,
        "wall_s": round(time.perf_counter() - t0, 3),
        "error": error,
    }
    metrics = getattr(agent, "episode_metrics", None)
    if callable(metrics) and error is None:
        row |= metrics() | estimate_errors
    return row


def _estimate_errors(env, agent: Agent) -> dict:
    """`perception_errors` of an agent that reports a joint estimate (`episode_metrics`), else {}."""
    metrics = getattr(agent, "episode_metrics", None)
    estimate = metrics() if callable(metrics) else {}
    return perception_errors(env, estimate) if "estimated_axis" in estimate else {}


def perception_errors(env, estimate: dict) -> dict:
    """Errors of an agent's joint estimate against the simulator's ground truth.

    `estimate` has `estimated_joint_type`, `estimated_axis` (3,), `estimated_pivot` (3,), and
    optionally `grasp_position` (3,), judged against the part where it is now (so call it at reset).
    Axis errors are angles between lines (degrees, sign ignored); the pivot error is the distance of
    the estimated pivot from the true axis line (revolute only).
    """
    sim = getattr(getattr(env, "unwrapped", env), "sim_env", None)
    if sim is None or not hasattr(sim, "joint_spec_world"):
        return {}
    out = joint_errors(sim.joint_spec_world(), estimate)
    if "grasp_position" in estimate:
        out["grasp_on_part"] = grasp_on_part(sim, estimate["grasp_position"])
        on_handle = grasp_on_handle(sim, estimate["grasp_position"])
        if on_handle is not None:
            out["grasp_on_handle"] = on_handle
    return out


def joint_errors(gt: dict, estimate: dict) -> dict:
    """`perception_errors`' joint part: the estimate against a ground-truth joint spec `gt`
    (`joint_spec_world()`: `joint_type` one-hot, `joint_axis` (3,), `joint_pivot` (3,))."""
    true_type = "revolute" if float(gt["joint_type"][0]) > 0.5 else "prismatic"
    axis = np.asarray(estimate["estimated_axis"], np.float64)
    true_axis = np.asarray(gt["joint_axis"], np.float64)
    true_axis /= np.linalg.norm(true_axis)
    cos = abs(float(axis @ true_axis) / max(np.linalg.norm(axis), 1e-12))
    out = {"true_joint_type": true_type, "joint_type_correct": estimate["estimated_joint_type"] == true_type,
           "axis_error_deg": round(math.degrees(math.acos(min(1.0, cos))), 2)}
    if true_type == "revolute":
        d = np.asarray(estimate["estimated_pivot"], np.float64) - np.asarray(gt["joint_pivot"], np.float64)
        out["pivot_error_m"] = round(float(np.linalg.norm(d - (d @ true_axis) * true_axis)), 4)
    return out


def grasp_on_part(sim, position) -> bool:
    """Whether a grasp position (3,) lies within GRASP_ON_PART_M of the moving part's visual mesh where
    the part is now (`sim`: the ManiSkill task)."""
    from agents.oracle import part_points_world

    return _within_grasp_tolerance(part_points_world(sim), position)


def grasp_on_handle(sim, position) -> bool | None:
    """Whether a grasp position (3,) lies within GRASP_ON_PART_M of the moving part's labelled handle
    visual where it is now; None where the part labels no handle. (A grasp on the door but 20 cm
    from its handle passes `grasp_on_part`.)"""
    from agents.oracle import handle_points_world

    handle = handle_points_world(sim)
    return None if handle is None else _within_grasp_tolerance(handle, position)


def _within_grasp_tolerance(points: np.ndarray, position) -> bool:
    """Whether position (3,) lies within GRASP_ON_PART_M of any of points (K, 3)."""
    return bool(np.linalg.norm(points - np.asarray(position), axis=1).min() <= GRASP_ON_PART_M)


MAX_WORKER_ENVS = 6
"""Envs a worker keeps (least recently used dropped first). Jobs come task by task, so this holds
one task's envs for every observation mode the policies use (4 in the full table); keeping all
17 x 4 cost ~100 MB each, ~7 GB per worker."""


class _Worker:
    """Per-process cache of envs and agents, so a worker builds each once per task."""

    def __init__(self, settings: EnvSettings, make_env: Callable, make_agent: Callable):
        self.settings, self.make_env, self.make_agent = settings, make_env, make_agent
        self.envs: OrderedDict[tuple[str, str], Any] = OrderedDict()
        self.agents: dict[str, Agent] = {}

    def _env(self, key: tuple[str, str]):
        if key in self.envs:
            self.envs.move_to_end(key)
        else:
            self.envs[key] = self.make_env(*key, self.settings)
            while len(self.envs) > MAX_WORKER_ENVS:
                _, old = self.envs.popitem(last=False)
                getattr(old, "close", lambda: None)()
        return self.envs[key]

    def __call__(self, job: Job) -> dict:
        spec = POLICIES.get(job.policy)
        obs_mode = spec.obs_mode if spec else "raw"
        key = (job.task, obs_mode)
        try:
            env = self._env(key)
            if job.policy not in self.agents:
                self.agents[job.policy] = self.make_agent(job.policy)
            return run_episode(env, self.agents[job.policy], job, self.settings.record_dir)
        except Exception as e:  # noqa: BLE001 - an env that fails on one instance must not end the table
            print(f"episode {job} failed in the env:\n{traceback.format_exc()}", file=sys.stderr)
            self.envs.pop(key, None)  # its state is unknown now: build it again for the next job
            return asdict(job) | {"success": False, "open_fraction": 0.0, "max_open_fraction": 0.0, "steps": 0,
                                  "wall_s": 0.0, "error": f"env: {type(e).__name__}: {e}"}


def _make_agent(name: str) -> Agent:
    return POLICIES[name].make()


_WORKER: _Worker | None = None


def _init_worker(settings, make_env, make_agent):
    global _WORKER
    import torch

    torch.set_num_threads(1)  # one core per worker process
    _WORKER = _Worker(settings, make_env, make_agent)


def _run_in_worker(group: list[Job]) -> list[dict]:
    assert _WORKER is not None
    return [_WORKER(job) for job in group]


def run_jobs(
    jobs: list[Job],
    settings: EnvSettings,
    workers: int = 1,
    make_env: Callable = make_suite_env,
    make_agent: Callable = _make_agent,
    progress: bool = True,
) -> list[dict]:
    """Run every job; rows come back in job order. `workers > 1` uses spawned processes."""
    from tqdm.auto import tqdm

    per_policy = defaultdict(int)
    for j in jobs:
        per_policy[j.policy] += 1
    bars = {
        p: tqdm(total=n, desc=f"{p:<11}", unit="ep", position=i, disable=not progress, leave=True)
        for i, (p, n) in enumerate(per_policy.items())
    }
    # Every policy's run of one episode (instance and seed) goes to the same worker, task by task: the
    # worker reuses its envs and agents, and the policies that read AOTNet's perception (aotnet and
    # the */aot rows) share one computation of it (`perceive`'s memo).
    by_episode: dict[tuple, list[int]] = defaultdict(list)
    for i, j in enumerate(jobs):
        by_episode[(j.task, j.object_id, j.joint, j.seed)].append(i)
    groups = [by_episode[k] for k in sorted(by_episode)]
    rows: list[dict | None] = [None] * len(jobs)

    def collect(group: list[int], group_rows: list[dict]) -> None:
        for i, row in zip(group, group_rows):
            rows[i] = row
            bars[jobs[i].policy].update()

    try:
        if workers <= 1:
            worker = _Worker(settings, make_env, make_agent)
            for group in groups:
                collect(group, [worker(jobs[i]) for i in group])
        else:
            ctx = mp.get_context("spawn")  # SAPIEN and torch do not survive fork safely
            with ctx.Pool(workers, _init_worker, (settings, make_env, make_agent)) as pool:
                job_groups = [[jobs[i] for i in group] for group in groups]
                for group, group_rows in zip(groups, pool.imap(_run_in_worker, job_groups, chunksize=1)):
                    collect(group, group_rows)
    finally:
        for b in bars.values():
            b.close()
    return [r for r in rows if r is not None]


# ----------------------------------------------------------------------------- statistics


def wilson_score(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """(centre, standard deviation) of the Wilson score interval of a success rate, as fractions.
    Unlike the binomial p(1-p)/n, the deviation stays positive at 0 or n successes."""
    if n == 0:
        return (0.5, 0.5 / z)
    p = successes / n
    den = 1 + z * z / n
    return (p + z * z / (2 * n)) / den, math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate, as fractions."""
    if n == 0:
        return (0.0, 1.0)
    centre, sd = wilson_score(successes, n, z)
    return (max(0.0, centre - z * sd), min(1.0, centre + z * sd))


def summarize(rows: list[dict]) -> dict:
    """`summary[policy] = {avg, ci95, per_task, per_task_ci95, n, max_open}`, percentages.

    `avg` is the mean over tasks of the per-task success rate (the paper's average over tasks);
    its interval is a normal approximation from the per-task Wilson score variances (binomial ones
    vanish for tasks at 0% or 100%, which gave zero-width intervals).
    """
    by_policy: dict[str, dict[str, list[bool]]] = defaultdict(lambda: defaultdict(list))
    opened: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        by_policy[r["policy"]][r["task"]].append(bool(r["success"]))
        if "max_open_fraction" in r:
            opened[r["policy"]].append(float(r["max_open_fraction"]))
    summary = {}
    for policy, per_task in by_policy.items():
        rates = {t: float(np.mean(v)) for t, v in per_task.items()}
        cis = {t: wilson_interval(sum(v), len(v)) for t, v in per_task.items()}
        avg = float(np.mean(list(rates.values())))
        var = sum(wilson_score(sum(v), len(v))[1] ** 2 for v in per_task.values()) / len(rates) ** 2
        half = 1.96 * math.sqrt(var)
        summary[policy] = {
            "avg": round(100 * avg, 2),
            "ci95": [round(100 * max(0.0, avg - half), 2), round(100 * min(1.0, avg + half), 2)],
            "per_task": {t: round(100 * p, 2) for t, p in rates.items()},
            "per_task_ci95": {t: [round(100 * lo, 2), round(100 * hi, 2)] for t, (lo, hi) in cis.items()},
            "n": sum(len(v) for v in per_task.values()),
            # The mean over episodes of the furthest the part got: progress that success hides
            # (an under-trained RL row at 0% that moves parts a little differs from one that never does).
            **({"max_open": round(100 * float(np.mean(opened[policy])), 2)} if opened[policy] else {}),
        }
    return summary
