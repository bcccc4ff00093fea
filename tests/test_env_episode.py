"""The env itself on the CPU simulator: gymnasium's checker, spaces, info, bad actions, success rules,
determinism, reconfiguration and the goal clouds.

Objects come from the procedural test set when its generator is available, else from the dev objects
in ../shared/partnet_mobility_dev (skipped with a reason where neither exists).
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aot_envs  # noqa: F401  (registers the ids)
from aot_envs.camera import CameraSpec
from aot_envs.env import part_front
from aot_envs.assets.sources import DEV_DATASET_DIR as DEV

ALLOWED_WARNINGS = ()  # every warning is an error; add (category, message regex) pairs here with a reason


def _source() -> dict:
    try:
        from aot_envs.assets.sources import list_instances

        if list_instances("procedural", "test", task="OpenCabinetDrawer"):
            return dict(asset_source="procedural")
    except Exception:
        pass
    if DEV.is_dir():
        return dict(asset_source="partnet", dataset_dir=str(DEV))
    pytest.skip(f"no objects: the procedural generator is unavailable and {DEV} is absent")


@pytest.fixture(scope="module")
def source():
    return _source()


@pytest.fixture(scope="module")
def raw_env(source):
    env = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="raw", **source)
    yield env
    env.close()


@pytest.fixture(scope="module")
def jp_env(source):
    env = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="raw_jp", **source)
    yield env
    env.close()


def _strict_check(env):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for category, message in ALLOWED_WARNINGS:
            warnings.filterwarnings("ignore", message=message, category=category)
        check_env(env.unwrapped, skip_render_check=True)


def test_check_env_passes_with_warnings_as_errors_raw(raw_env):
    _strict_check(raw_env)


def test_check_env_passes_with_warnings_as_errors_raw_jp(jp_env):
    _strict_check(jp_env)


def test_check_env_passes_with_warnings_as_errors_aot_gt(source):
    env = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="aot_gt", **source)
    _strict_check(env)
    obs, _ = env.reset(seed=0)
    from aot_envs.observations import aot_vector_layout, decode_aot

    layout = aot_vector_layout()
    decoded = decode_aot(layout, obs["aot"])
    fit = env.unwrapped.sim_env.aot_gt_fit
    assert decoded["template"] == fit["template"] and decoded["joint_type"] == "prismatic"
    assert fit["loss"] < 0.01  # the fitted template lies on the grasped region (mean |sdf| < 1 cm)
    env.close()


def test_one_time_limit_and_the_documented_wrappers(raw_env):
    names, env = [], raw_env
    while isinstance(env, gym.Wrapper):
        names.append(type(env).__name__)
        env = env.env
    assert names.count("TimeLimit") == 1
    assert type(env).__name__ == "AOTGymEnv"


def test_observations_are_in_space_and_info_has_the_required_keys(jp_env):
    obs, info = jp_env.reset(seed=5)
    assert jp_env.observation_space.contains(obs)
    for key in ("success", "open_fraction", "object_id", "joint", "category"):
        assert key in info
    assert info["open_fraction"] == pytest.approx(0.0, abs=1e-3)
    assert isinstance(info["success"], bool) and isinstance(info["object_id"], str)
    base = jp_env.unwrapped.sim_env
    spec = base.joint_spec_world()
    np.testing.assert_allclose(obs["joint_axis"], spec["joint_axis"], atol=1e-6)
    assert obs["joint_type"].tolist() == [0.0, 1.0]  # a drawer is prismatic
    assert np.linalg.norm(obs["joint_axis"]) == pytest.approx(1.0, abs=1e-5)
    obs2, reward, terminated, truncated, info2 = jp_env.step(np.zeros(7, np.float32))
    assert jp_env.observation_space.contains(obs2) and 0.0 <= reward <= 1.0


def test_step_observations_match_maniskills_poses_and_keep_the_episode_entries(jp_env):
    # Poses are read through SAPIEN directly on the CPU, and the episode-fixed entries are clipped
    # once at reset: both must read as ManiSkill's own values, and a caller editing one step's
    # observation must not change the next.
    obs0, _ = jp_env.reset(seed=4)
    sim = jp_env.unwrapped.sim_env
    rng = np.random.RandomState(4)
    for _ in range(4):
        obs0["cloud_initial"][:] = 0.0
        obs, _, _, _, _ = jp_env.step(rng.uniform(-1, 1, 7).astype(np.float32))
        np.testing.assert_allclose(obs["tcp_pose"], sim.agent.tcp.pose.raw_pose[0].numpy(), atol=1e-6)
        np.testing.assert_allclose(obs["part_pose"], sim.target_link.pose.raw_pose[0].numpy(), atol=1e-6)
        np.testing.assert_array_equal(obs["cloud_initial"], np.clip(sim.cloud_initial, -5, 5))
        np.testing.assert_array_equal(obs["joint_axis"], sim.joint_spec_world()["joint_axis"])
        obs0 = obs


def test_bad_actions_raise_and_out_of_range_actions_are_clipped(raw_env):
    raw_env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        raw_env.step(np.array([0, 0, np.nan, 0, 0, 0, 0], np.float32))
    with pytest.raises(ValueError, match="shape"):
        raw_env.step(np.zeros(6, np.float32))
    clipped = raw_env.unwrapped.validate_action(np.array([5, -5, 0.5, 0, 0, 0, 2], np.float32))
    assert clipped.tolist() == [1, -1, 0.5, 0, 0, 0, 1]


def test_goal_clouds_cover_the_target_part(raw_env):
    obs, _ = raw_env.reset(seed=1)
    base = raw_env.unwrapped.sim_env
    assert obs["cloud_valid"].tolist() == [1.0, 1.0]
    for n in base.raw_part_points:
        assert n >= 200, f"the target part covers only {n} pixels of a goal render"
    for mask in base.cloud_part_mask:
        assert mask.sum() > 0, "the resampled cloud lost the target part"
    # The final cloud shows the part moved: the clouds differ where the part is.
    assert np.abs(obs["cloud_final"].mean(0) - obs["cloud_initial"].mean(0)).max() > 0.01
    # Cropped to the object: nothing below the floor (ground removed) beyond the depth noise.
    assert obs["cloud_initial"][:, 2].min() > -0.02


def test_hidden_part_gives_a_flagged_zero_cloud(source):
    env = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="raw", camera=CameraSpec(far=0.05), **source)
    obs, info = env.reset(seed=0)
    assert obs["cloud_valid"].tolist() == [0.0, 0.0] and not info["cloud_valid"]
    assert np.isfinite(obs["cloud_initial"]).all() and (obs["cloud_initial"] == 0).all()
    env.close()


def test_hidden_part_gives_a_flagged_zero_aot_vector(source):
    # AOTNet has nothing to perceive; the observation says so instead of the reset raising.
    env = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="aot", camera=CameraSpec(far=0.05), **source)
    obs, _ = env.reset(seed=0)
    assert obs["cloud_valid"].tolist() == [0.0, 0.0]
    assert obs["aot"].shape == env.observation_space["aot"].shape and (obs["aot"] == 0).all()
    assert env.unwrapped.sim_env.aot_perception is None
    # AOTNet's policy holds still (and fails the episode) rather than raising.
    from agents.aotnet.policy import AOTNetAgent

    agent = AOTNetAgent()
    agent.reset(obs, {})
    action = agent.act(obs)
    assert action.shape == env.action_space.shape and (action == 0).all()
    env.step(action)
    env.close()


def test_flung_open_part_is_not_a_success(raw_env):
    raw_env.reset(seed=0)
    base = raw_env.unwrapped.sim_env
    base.set_open_fraction(0.95)
    info = base.evaluate()
    assert bool(info["opened"][0]) and not bool(info["controlled"][0]) and not bool(info["success"][0])


def test_a_part_gravity_would_open_stays_shut_untouched(source):
    # A tilt sash whose closed pose leans out fell 10% open in 3 s before the env held it
    # (`aot_envs.assets.joint_hold`; `bench/untouched_drift.py` runs every instance).
    if source["asset_source"] != "procedural":
        pytest.skip("needs the procedural window")
    env = gym.make("AOT/OpenWindow-v0", obs_mode="raw", **source)
    try:
        _, info = env.reset(seed=0, options={"object_id": "proc_Window_100003", "joint": "joint_0"})
        assert env.unwrapped.sim_env.hold_effort > 0
        still = np.zeros(env.action_space.shape, np.float32)
        still[6] = 1.0
        for _ in range(40):
            _, _, _, _, info = env.step(still)
        assert float(info["open_fraction"]) < 0.01
    finally:
        env.close()


def test_fingers_closed_on_each_other_do_not_read_as_contact(raw_env):
    # The gripper starts away from the object; closed, its fingers press on each other, which is
    # no contact with the world (a hook that lost the part must not read as holding it).
    raw_env.reset(seed=0)
    close = np.zeros(raw_env.action_space.shape, np.float32)
    close[6] = -1.0
    for _ in range(10):
        obs, *_ = raw_env.step(close)
    assert float(np.asarray(obs["gripper_opening"]).reshape(-1)[0]) < 0.004
    np.testing.assert_array_equal(np.asarray(obs["finger_contact"]).reshape(-1), [0.0, 0.0])


def test_reconfigures_only_when_the_instance_changes(raw_env):
    base = raw_env.unwrapped.sim_env
    keys = sorted({i.key for i in base.instances})
    first = keys[0].split(":")
    raw_env.reset(seed=0, options={"object_id": first[0], "joint": first[1]})
    art = base.object
    raw_env.reset(seed=1, options={"object_id": first[0], "joint": first[1]})
    assert base.object is art
    if len(keys) > 1:
        other = keys[1].split(":")
        _, info = raw_env.reset(seed=0, options={"object_id": other[0], "joint": other[1]})
        assert base.object is not art and f"{info['object_id']}:{info['joint']}" == keys[1]
    with pytest.raises(ValueError, match="valid") as unknown:
        raw_env.reset(options={"object_id": "no-such-object"})
    assert keys[0] in str(unknown.value) and str(unknown.value).count(":joint") <= base.LISTED_INSTANCES
    with pytest.raises(ValueError, match=f"the object's joints in it: {keys[0]}"):  # a wrong joint
        raw_env.reset(options={"object_id": first[0], "joint": "no-such-joint"})


def test_same_seed_same_rollout(raw_env, source):
    other = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="raw", **source)
    rng = np.random.RandomState(0)
    actions = rng.uniform(-1, 1, (15, 7)).astype(np.float32)
    for env in (raw_env, other):
        env.reset(seed=11)
    trajectories = []
    for env in (raw_env, other):
        obs, info = env.reset(seed=11)
        traj = [obs]
        for a in actions:
            traj.append(env.step(a)[0])
        trajectories.append(traj)
    for o1, o2 in zip(*trajectories):
        for key in o1:
            np.testing.assert_array_equal(o1[key], o2[key], err_msg=key)
    other.close()


def test_aot_mode_without_an_aotnet_provider_says_so(source, monkeypatch):
    from aot_envs import env as env_module

    monkeypatch.setitem(env_module.AOT_PROVIDERS, "aot", "agents.aotnet.no_such_module:perceive")
    with pytest.raises(NotImplementedError, match="issue 5"):
        gym.make("AOT/OpenDoor-v0", obs_mode="aot", **source)


def test_aot_mode_returns_the_providers_vector(source):
    from aot_envs.observations import aot_vector_layout

    vec = np.linspace(-1, 1, aot_vector_layout().dim).astype(np.float32)
    env = gym.make("AOT/OpenCabinetDrawer-v0", obs_mode="aot", aot_provider=lambda e: vec, **source)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["aot"], vec)
    assert env.observation_space.contains(obs)
    env.close()


def test_part_front_picks_the_side_the_part_sits_on():
    box = np.array([-0.3, -0.5, 0.0]), np.array([0.3, 0.5, 1.0])
    np.testing.assert_allclose(part_front(np.array([-0.29, 0.1, 0.5]), box), [-1, 0, 0])
    np.testing.assert_allclose(part_front(np.array([0.0, 0.48, 0.5]), box), [0, 1, 0])
    # A part in the middle of the top (a lid) faces the canonical front.
    np.testing.assert_allclose(part_front(np.array([0.0, 0.0, 1.0]), box), [-1, 0, 0])


def test_a_part_standing_out_of_its_body_faces_that_side_even_near_another_side():
    # A three-gang switch plate 1 cm thick (x in [0, 0.01]), 12 cm wide, toggles 2 cm proud of its
    # front: a side toggle's centre lies halfway into the object's depth and 2 cm from its side.
    box = np.array([-0.02, -0.06, 0.0]), np.array([0.01, 0.06, 0.12])
    plate = np.array([0.0, -0.06, 0.0]), np.array([0.01, 0.06, 0.12])
    side_toggle = np.array([-0.01, 0.04, 0.06])
    np.testing.assert_allclose(part_front(side_toggle, box), [0, 1, 0])  # the object's box alone misleads
    np.testing.assert_allclose(part_front(side_toggle, box, plate), [-1, 0, 0])
    # A handle that stands out of the back of its body faces the back.
    np.testing.assert_allclose(part_front(np.array([0.015, 0.0, 0.06]), (box[0], box[1] + [0.01, 0, 0]), plate), [1, 0, 0])


@pytest.mark.gpu
def test_builds_with_several_envs_on_the_gpu(source):
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("needs a CUDA GPU")
    from aot_envs.env import AOTEnv

    env = AOTEnv(task="OpenCabinetDrawer", obs_mode="raw", num_envs=2, sim_backend="physx_cuda", **source)
    obs, _ = env.reset(seed=0)
    assert obs["tcp_pose"].shape == (2, 7)
    obs, reward, *_ = env.step(torch.zeros(2, 7))
    assert reward.shape == (2,)
    env.close()


def test_lean_ee_controller_matches_maniskills_pd_ee_delta_pose(raw_env):
    # `aot_envs.gripper` recomputes ManiSkill's pd_ee_delta_pose target in numpy: from the same state
    # and action (in range, clipped, and with a rotation norm > 1) both give the same joint targets.
    import torch
    from mani_skill.agents.controllers.pd_ee_pose import PDEEPoseController

    from aot_envs.gripper import LeanEEDeltaPoseController

    root = raw_env.unwrapped.sim_env.agent.controller.controllers["root"]
    assert isinstance(root, LeanEEDeltaPoseController)
    raw_env.reset(seed=5)
    rng = np.random.RandomState(1)
    for i in range(12):
        action = torch.tensor(rng.uniform(-1.5, 1.5, (1, 6)), dtype=torch.float32)
        PDEEPoseController.set_action(root, action)
        expected_qpos, expected_pose = root._target_qpos.clone(), root._target_pose.raw_pose.clone()
        target = root.lean_target_pose(action)
        root.set_action(action)
        assert root._target_qpos.dtype == expected_qpos.dtype and root._target_qpos.shape == expected_qpos.shape
        torch.testing.assert_close(root._target_qpos, expected_qpos, atol=1e-4, rtol=0)
        drives = torch.cat([joint.drive_target for joint in root.joints], dim=-1)  # what the physx joints hold
        torch.testing.assert_close(drives, root._target_qpos, atol=0, rtol=0)
        pose = torch.tensor(np.concatenate([target.p, target.q]), dtype=torch.float32)[None]
        sign = torch.sign((pose[:, 3:] * expected_pose[:, 3:]).sum())  # q and -q are one rotation
        torch.testing.assert_close(pose[:, :3], expected_pose[:, :3], atol=1e-5, rtol=0)
        torch.testing.assert_close(sign * pose[:, 3:], expected_pose[:, 3:], atol=1e-5, rtol=0)
        raw_env.step(rng.uniform(-1, 1, 7).astype(np.float32))  # a new state for the next comparison


def test_lean_gripper_controller_matches_maniskills_mimic_controller(raw_env):
    # `aot_envs.gripper` recomputes the fingers' PDJointPosMimicController target in numpy: for the
    # same actions (in range and clipped) both write identical float32 drive targets.
    import torch
    from mani_skill.agents.controllers.pd_joint_pos import PDJointPosMimicController

    from aot_envs.gripper import LeanMimicGripperController

    fingers = raw_env.unwrapped.sim_env.agent.controller.controllers["gripper"]
    assert isinstance(fingers, LeanMimicGripperController)
    raw_env.reset(seed=5)
    for value in (-2.0, -1.0, -0.37, 0.0, 0.5, 1.0, 3.0):
        action = torch.tensor([[value]], dtype=torch.float32)
        PDJointPosMimicController.set_action(fingers, action)
        expected = fingers._target_qpos.clone()
        fingers.set_action(action)
        assert fingers._target_qpos.dtype == expected.dtype and fingers._target_qpos.shape == expected.shape
        torch.testing.assert_close(fingers._target_qpos, expected, atol=0, rtol=0)
        drives = torch.cat([joint.drive_target for joint in fingers.joints], dim=-1)
        torch.testing.assert_close(drives, expected, atol=0, rtol=0)
    with pytest.raises(ValueError, match="expects a"):
        fingers.set_action(torch.zeros(1, 2))


def test_reach_distance_equals_the_nearest_part_point(raw_env):
    import torch

    sim = raw_env.unwrapped.sim_env
    raw_env.reset(seed=2)
    rng = np.random.RandomState(2)
    for _ in range(5):
        raw_env.step(rng.uniform(-1, 1, 7).astype(np.float32))
        brute = torch.linalg.norm(sim._part_points_world() - sim.agent.tcp.pose.p[:, None], dim=-1).min(dim=1).values
        torch.testing.assert_close(sim._tcp_to_part_distance(), brute, atol=1e-5, rtol=0)


def _oracle_rollout(env, options: dict, steps: int = 90) -> list[np.ndarray]:
    from agents.oracle import OracleAgent

    obs, info = env.reset(seed=3, options=options)
    agent = OracleAgent()
    agent.reset(obs, info, env=env)
    out = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(agent.act(obs, info))
        out.append(np.concatenate([obs["tcp_pose"], obs["gripper_opening"], [info["open_fraction"]]]))
    return out


def test_reconfigured_reset_replays_a_contact_rich_episode(raw_env):
    # The oracle grasps and pulls (contacts from about step 50): a rebuilt scene replays it exactly,
    # whatever ran in it before (PhysX contact state survives a plain reset's teleports).
    _, info = raw_env.reset(seed=3)
    options = {"object_id": info["object_id"], "joint": info["joint"], "reconfigure": True}
    first = _oracle_rollout(raw_env, options)
    assert first[-1][-1] > 0.05  # the drawer moved: the rollout had contacts
    again = _oracle_rollout(raw_env, options)
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_a_grasp_is_on_the_handle_only_near_the_labelled_handle(raw_env):
    from agents.evaluation import GRASP_ON_PART_M, grasp_on_handle, grasp_on_part
    from agents.oracle import handle_points_world, part_points_world

    raw_env.reset(seed=1)
    sim = raw_env.unwrapped.sim_env
    handle, part = handle_points_world(sim), part_points_world(sim)
    assert handle is not None, "the procedural drawers label their handle"
    assert grasp_on_handle(sim, handle.mean(0) + [0.0, 0.0, 0.5 * GRASP_ON_PART_M]) is True
    # A point of the drawer's front far from the handle: on the part, off the handle.
    far = part[np.argmax(np.linalg.norm(part - handle.mean(0), axis=1))]
    assert grasp_on_part(sim, far) and grasp_on_handle(sim, far) is False
