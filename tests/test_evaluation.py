"""The evaluator gives exact numbers with scripted fake agents on two tasks.

A fake env succeeds when the agent pushes +1 for three steps; `always` does, `never` does not.
No simulator is involved, so this checks the loop, the job plan and the statistics alone.
"""

import gymnasium as gym
import numpy as np
import pytest

from agents import evaluation as ev
from aot_envs.assets.instance import Instance


class FakeEnv(gym.Env):
    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, task):
        self.task, self.pushes, self.t = task, 0, 0

    def _info(self):
        frac = min(1.0, self.pushes / 3)
        return {"success": frac >= 0.8, "open_fraction": frac, "object_id": "x", "joint": "j",
                "category": "c"}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.pushes, self.t = 0, 0
        return np.zeros(1, np.float32), self._info()

    def step(self, action):
        self.t += 1
        self.pushes += int(action[0] > 0)
        info = self._info()
        return np.zeros(1, np.float32), 0.0, info["success"], self.t >= 10, info


class Scripted:
    def __init__(self, sign):
        self.sign = sign

    def reset(self, obs, info):
        pass

    def act(self, obs, info):
        return np.array([self.sign], np.float32)


def fake_env(task, obs_mode, settings):
    return FakeEnv(task)


def fake_agent(name):
    return Scripted(+1.0 if name == "always" else -1.0)


def _inst(task, k):
    return Instance(f"obj{k}", None, "c", task, "j", "l", "revolute", None, 0.0, 1.0, 1.0)


@pytest.mark.parametrize("workers", [1, 2])
def test_exact_numbers_with_fake_agents(workers):
    policies = [ev.PolicySpec("always", "raw", "x:y"), ev.PolicySpec("never", "raw", "x:y")]
    by_task = {t: [_inst(t, k) for k in range(3)] for t in ("OpenDoor", "OpenCabinetDrawer")}
    jobs = ev.plan_jobs(policies, ["OpenDoor", "OpenCabinetDrawer"], by_task, episodes=4, seed=7)
    assert len(jobs) == 2 * 2 * 4
    # Every policy gets exactly the same (instance, seed) pairs.
    pairs = {p.name: sorted((j.task, j.object_id, j.seed) for j in jobs if j.policy == p.name) for p in policies}
    assert pairs["always"] == pairs["never"]
    assert {j.seed for j in jobs} == {7, 8, 9, 10}

    rows = ev.run_jobs(jobs, ev.EnvSettings(), workers=workers, make_env=fake_env, make_agent=fake_agent,
                       progress=False)
    assert [r["policy"] for r in rows] == [j.policy for j in jobs]
    s = ev.summarize(rows)
    assert s["always"]["avg"] == 100.0 and s["never"]["avg"] == 0.0
    assert s["always"]["per_task"] == {"OpenDoor": 100.0, "OpenCabinetDrawer": 100.0}
    assert s["always"]["n"] == s["never"]["n"] == 8
    assert all(r["steps"] == 3 for r in rows if r["policy"] == "always")
    assert all(r["steps"] == 10 and r["open_fraction"] == 0.0 for r in rows if r["policy"] == "never")
    lo, hi = s["always"]["per_task_ci95"]["OpenDoor"]
    assert 0 < lo < 100 and hi == 100.0


def test_average_interval_has_width_when_every_task_is_all_or_nothing():
    rows = [{"policy": "p", "task": t, "success": ok} for t, ok in (("A", True), ("B", False)) for _ in range(3)]
    s = ev.summarize(rows)["p"]
    assert s["avg"] == 50.0
    lo, hi = s["ci95"]
    assert lo < 50.0 < hi  # binomial variances are 0 here; Wilson's are not
    centre, sd = ev.wilson_score(3, 3)
    assert sd > 0 and centre < 1.0


def test_wilson_interval_by_hand():
    # 5 of 10 at z=1.96: centre 0.5, half-width 1.96*sqrt(0.025+0.0096)/1.384 = 0.2634.
    lo, hi = ev.wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)


def test_bad_names_are_refused():
    with pytest.raises(ValueError, match="valid policies"):
        ev.resolve_policies("oracle,alphago")
    with pytest.raises(ValueError, match="valid tasks"):
        ev.resolve_tasks("OpenDoor,OpenTheFridge")
    assert ev.resolve_tasks("AOT/OpenDoor-v0,OpenCabinetDrawer") == ["OpenDoor", "OpenCabinetDrawer"]
    assert len(ev.resolve_tasks("all")) == 17


def test_failures_are_blamed_on_the_first_stage_that_failed():
    from agents.report import failure_stage

    base = {"success": False, "joint_type_correct": True, "axis_error_deg": 3.0, "pivot_error_m": 0.02,
            "grasp_on_part": True}
    assert failure_stage(base | {"success": True}) is None
    assert failure_stage(base | {"joint_type_correct": False, "axis_error_deg": 80.0}) == "perception: joint type"
    assert failure_stage(base | {"axis_error_deg": 40.0, "grasp_on_part": False}) == "perception: axis"
    assert failure_stage(base | {"pivot_error_m": 0.3}) == "perception: pivot"
    assert failure_stage(base | {"grasp_on_part": False}) == "grasp: off the part"
    assert failure_stage(base | {"grasp_on_handle": False}) == "grasp: on the part, off its labelled handle"
    assert failure_stage(base | {"grasp_on_handle": True}).startswith("interaction")
    assert failure_stage(base).startswith("interaction")
    assert failure_stage({"success": False}) is None  # no estimate recorded (not an AOTNet row)


def test_the_failure_analysis_counts_stages_and_points_at_the_largest():
    from agents.report import WHERE_TO_LOOK, failure_analysis

    ok = {"policy": "aotnet", "task": "OpenDoor", "success": True}
    wrong_type = {"policy": "aotnet", "task": "OpenDoor", "success": False, "joint_type_correct": False,
                  "axis_error_deg": 80.0}
    slipped = wrong_type | {"task": "TurnFaucet", "joint_type_correct": True, "axis_error_deg": 2.0}
    text = failure_analysis({"episodes": [ok, wrong_type, wrong_type, slipped]})
    assert "AOTNet failed 3 of 4 episodes" in text
    assert "| perception: joint type | 2 |" in text
    assert f"*perception: joint type* (2); the next improvement lies in {WHERE_TO_LOOK['perception: joint type']}" in text


class Crashing(Scripted):
    def act(self, obs, info):
        raise ValueError("no grasp found")


def test_an_agent_error_is_a_recorded_failure_not_a_crash():
    job = ev.Job("crash", "OpenDoor", "c", "obj0", "j", 0)
    row = ev.run_episode(FakeEnv("OpenDoor"), Crashing(1.0), job)
    assert row["success"] is False and row["steps"] == 0
    assert row["error"] == "ValueError: no grasp found"


def test_errors_count_as_their_own_stage():
    from agents.report import failure_stage

    assert failure_stage({"success": False, "error": "env: ValueError: x"}).startswith("error")


class RenderingFakeEnv(FakeEnv):
    def render(self):
        return np.full((16, 16, 3), 10 * self.t, np.uint8)


def test_record_writes_one_video_per_episode(tmp_path):
    job = ev.Job("sac/raw", "OpenDoor", "c", "obj0", "j", 3)
    row = ev.run_episode(RenderingFakeEnv("OpenDoor"), Scripted(1.0), job, record_dir=str(tmp_path))
    assert row["success"]
    video = tmp_path / "sac-raw__OpenDoor__obj0__j__3.mp4"
    assert video.stat().st_size > 0
    import imageio

    assert len(imageio.mimread(video)) == row["steps"] + 1  # the reset frame and one per step


def test_worker_keeps_a_bounded_number_of_envs_and_closes_the_rest():
    made, closed = [], []

    class Tracked(FakeEnv):
        def close(self):
            closed.append(self.task)

    def make(task, obs_mode, settings):
        made.append((task, obs_mode))
        return Tracked(task)

    worker = ev._Worker(ev.EnvSettings(), make, fake_agent)
    tasks = [f"T{i}" for i in range(ev.MAX_WORKER_ENVS + 3)]
    for task in tasks + tasks[-2:]:  # the last two again: still cached, not rebuilt
        row = worker(ev.Job("always", task, "c", "x", "j", 0))
        assert row["success"]
    assert len(made) == len(tasks) and len(worker.envs) == ev.MAX_WORKER_ENVS
    assert closed == tasks[:3]  # least recently used first


def test_the_published_table_renders_all_its_files(tmp_path):
    # The render that `evaluate.py --table` ends with: table, plot, README block, results/README.md.
    from agents import report

    jobs = ev.plan_jobs([ev.PolicySpec("always", "raw", "x:y"), ev.PolicySpec("never", "raw", "x:y")],
                        ["OpenDoor"], {"OpenDoor": [_inst("OpenDoor", 0)]}, episodes=2, seed=0)
    rows = ev.run_jobs(jobs, ev.EnvSettings(), workers=1, make_env=fake_env, make_agent=fake_agent, progress=False)
    result = {"config": {"split": "test", "asset_source": "procedural", "episodes": 2, "seed": 0},
              "meta": {}, "episodes": rows, "summary": ev.summarize(rows)}
    (tmp_path / "eval.json").write_text(__import__("json").dumps(result))
    readme = tmp_path / "repo_README.md"
    readme.write_text(f"intro\n{report.README_BEGIN}\nold\n{report.README_END}\nrest\n")
    report.render_all(tmp_path / "eval.json", readme=readme)
    assert "| always | 100.0" in readme.read_text() and "old" not in readme.read_text()
    assert "checkpoints/rl/{algo}__{obs}.pt" in (tmp_path / "README.md").read_text()  # results/README.md
    assert (tmp_path / "table.md").exists() and (tmp_path / "success_by_task.png").stat().st_size > 0


def test_the_report_cli_says_what_it_needs_instead_of_a_traceback(tmp_path):
    import subprocess
    import sys
    run = lambda *a: subprocess.run([sys.executable, "-m", "agents.report", *a], capture_output=True, text=True)  # noqa: E731
    missing = run(str(tmp_path / "nope.json"))
    assert missing.returncode != 0 and "no evaluator JSON" in missing.stderr and "Traceback" not in missing.stderr
    usage = run("--help")
    assert usage.returncode == 0 and "usage: python -m agents.report" in usage.stdout


def test_the_table_header_names_the_latest_run_of_each_merged_policy():
    # `--merge-into` replaces some policies' rows; the header must not claim the first run's commit
    # for rows that a later commit produced.
    from agents.report import render_markdown

    result = {"config": {"split": "test", "asset_source": "procedural", "episodes": 1, "seed": 0},
              "meta": {"command": "python evaluate.py --table", "wall_s": 1.0, "cpu_count": 2, "git_commit": "a" * 40,
                       "merges": [{"policies": ["aotnet", "oracle"], "git_commit": "b" * 40, "date": "2026-12-20T01:00:00Z"},
                                  {"policies": ["aotnet"], "git_commit": "c" * 40, "date": "2026-12-21T01:00:00Z"}]},
              "episodes": [], "summary": ev.summarize([])}
    head = render_markdown(result).split("## Average")[0]
    assert "git aaaaaaaaaa" in head  # the first run, for the rows never re-run
    assert "oracle on git bbbbbbbbbb (2026-12-20); aotnet on git cccccccccc (2026-12-21)" in head


def test_env_settings_reach_gym_make(monkeypatch):
    calls = []
    monkeypatch.setattr(gym, "make", lambda env_id, **kw: calls.append(dict(kw, env_id=env_id)))
    ev.make_suite_env("OpenDoor", "raw", ev.EnvSettings(num_points=300))
    ev.make_suite_env("OpenDoor", "raw", ev.EnvSettings())
    assert calls[0]["env_id"] == "AOT/OpenDoor-v0" and calls[0]["num_points"] == 300
    assert "num_points" not in calls[1]  # the default leaves the env's own
