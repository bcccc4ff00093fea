"""The suite's flying gripper: ManiSkill's `floating_panda_gripper` with a lean CPU `pd_ee_delta_pose`.

ManiSkill's `PDEEPoseController.set_action` does its pose algebra (base-frame TCP pose, Euler delta,
quaternion product) as some hundred batched torch ops on (1, 4) tensors and reads the TCP pose twice;
on the one-env CPU backend that is about 2 ms of Python overhead per control step, more than the
physics. `LeanEEDeltaPoseController` computes the same target pose once, in float64 numpy, and
hands it to the same pinocchio IK (`Kinematics.compute_ik`'s CPU solver, with its settings) and the
same joint drives. The action's meaning (clip to [-1, 1], scale by the config's bounds, rotation
clipped by norm then scaled by `rot_lower`, "root_translation:root_aligned_body_rotation" frame) is
unchanged; target pose and joint targets agree with ManiSkill's to float32 rounding
(tests/test_env_episode.py checks it). That rounding is the only difference: in contact-rich
episodes it grows as any float perturbation of a physics rollout does. `LeanMimicGripperController`
does the same for the fingers' `PDJointPosMimicController` (one scaled target, mirrored onto the
mimic joint), with ManiSkill's float32 arithmetic, so its targets are identical. Any other
configuration, and the GPU backend, take ManiSkill's own path.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import sapien
import torch

from mani_skill.agents.controllers.pd_ee_pose import PDEEPoseController, PDEEPoseControllerConfig
from mani_skill.agents.controllers.pd_joint_pos import PDJointPosMimicController, PDJointPosMimicControllerConfig
from mani_skill.agents.robots.floating_panda_gripper.floating_panda_gripper import FloatingPandaGripper

LEAN_FRAME = "root_translation:root_aligned_body_rotation"
"""The only control frame the lean path implements (ManiSkill's default, the suite's)."""


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions: (4,), (4,) -> (4,)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_from_euler_xyz(angles: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of R = X(a) Y(b) Z(c) (ManiSkill's `euler_angles_to_matrix(angles, "XYZ")`): (3,) -> (4,)."""
    half = np.asarray(angles, np.float64) / 2
    c, s = np.cos(half), np.sin(half)
    qx = np.array([c[0], s[0], 0.0, 0.0])
    qy = np.array([c[1], 0.0, s[1], 0.0])
    qz = np.array([c[2], 0.0, 0.0, s[2]])
    return quat_multiply(quat_multiply(qx, qy), qz)


class LeanEEDeltaPoseController(PDEEPoseController):
    """`PDEEPoseController` whose CPU, one-env, delta, root-frame `set_action` skips torch's per-op overhead."""

    def _takes_lean_path(self) -> bool:
        c = self.config
        return (_one_cpu_env(self) and c.use_delta and not c.use_target and not c.interpolate and c.normalize_action
                and c.frame == LEAN_FRAME)

    def _scaled_action(self, action: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Normalized (1, 6) action -> (translation (3,), Euler rotation (3,)) in the base frame, float64."""
        a = action.detach().cpu().numpy().astype(np.float64).reshape(-1)
        if a.shape != (6,):
            raise ValueError(f"{type(self).__name__} expects a (1, 6) action, got {tuple(action.shape)}")
        if not hasattr(self, "_lean_bounds"):
            self._lean_bounds = (self.action_space_low.cpu().numpy().astype(np.float64),
                                 self.action_space_high.cpu().numpy().astype(np.float64))
        low, high = self._lean_bounds
        translation = 0.5 * (high[:3] + low[:3]) + 0.5 * (high[:3] - low[:3]) * np.clip(a[:3], -1.0, 1.0)
        rotation = a[3:]
        norm = np.linalg.norm(rotation)
        if norm > 1:  # ManiSkill clips the rotation by norm, not per axis
            rotation = rotation / norm
        return translation, rotation * np.asarray(self.config.rot_lower, np.float64)

    def lean_target_pose(self, action: torch.Tensor) -> sapien.Pose:
        """The TCP target in the base frame for a normalized (1, 6) action: ManiSkill's `_target_pose`."""
        translation, rotation = self._scaled_action(action)
        # The TCP in the base frame, read once (ManiSkill reads it again for the GPU-only delta IK).
        ee_at_base = self.root_link._objs[0].entity_pose.inv() * self.ee_link._objs[0].entity_pose
        q = quat_multiply(quat_from_euler_xyz(rotation), np.asarray(ee_at_base.q, np.float64))
        return sapien.Pose(np.asarray(ee_at_base.p, np.float64) + translation, q / np.linalg.norm(q))

    def _solve_ik(self, target: sapien.Pose) -> torch.Tensor | None:
        """(1, dof) joint targets reaching `target`, or None: `Kinematics.compute_ik`'s CPU path, called
        with the sapien pose directly (no round trip through a batched `Pose`)."""
        k = self.kinematics
        if not hasattr(self, "_lean_ik_indices"):
            self._lean_ik_indices = (k.pmodel_active_joint_indices.cpu().numpy(),
                                     k.pmodel_controlled_joint_indices.cpu().numpy())
        active, controlled = self._lean_ik_indices
        q0 = self.articulation.get_qpos()[0].cpu().numpy()[active]
        result, success, _ = k.pmodel.compute_inverse_kinematics(
            k.end_link_idx, target, initial_qpos=q0, active_qmask=k.qmask, max_iterations=100)
        if not success:
            return None
        return torch.as_tensor(result[controlled], dtype=torch.float32, device=self.device)[None]

    def set_drive_targets(self, targets: torch.Tensor):
        if not self._takes_lean_path():
            return super().set_drive_targets(targets)
        _write_drive_targets(self.joints, targets.detach().cpu().numpy())

    def set_action(self, action: torch.Tensor):
        if not self._takes_lean_path():
            return super().set_action(action)
        target = self.lean_target_pose(action)
        self._step = 0
        self._start_qpos = self.qpos
        self._target_qpos = self._solve_ik(target)
        if self._target_qpos is None:  # as ManiSkill: hold the current joints
            self._target_qpos = self._start_qpos
        self.set_drive_targets(self._target_qpos)


@dataclasses.dataclass
class LeanEEDeltaPoseControllerConfig(PDEEPoseControllerConfig):
    controller_cls = LeanEEDeltaPoseController


class LeanMimicGripperController(PDJointPosMimicController):
    """The fingers' `PDJointPosMimicController` whose CPU, one-env, absolute, normalized `set_action`
    computes its (1, 2) target in numpy (ManiSkill: a dozen torch ops and two qpos reads)."""

    def _takes_lean_path(self) -> bool:
        c = self.config
        return _one_cpu_env(self) and not c.use_delta and not c.interpolate and c.normalize_action

    def set_action(self, action: torch.Tensor):
        if not self._takes_lean_path():
            return super().set_action(action)
        a = action.detach().cpu().numpy().astype(np.float32).reshape(-1)
        if a.shape != (1,):
            raise ValueError(f"{type(self).__name__} expects a (1, 1) action, got {tuple(action.shape)}")
        if not hasattr(self, "_lean_mimic"):
            self._lean_mimic = tuple(x.cpu().numpy() for x in (
                self.action_space_low, self.action_space_high, self.control_joint_indices,
                self.mimic_joint_indices, self.mimic_control_joint_indices, self._multiplier, self._offset))
        low, high, control, mimic, mimic_control, multiplier, offset = self._lean_mimic
        # ManiSkill's `clip_and_scale_action` and mimic rule, in the same float32 order.
        value = np.float32(0.5) * (high + low) + np.float32(0.5) * (high - low) * np.clip(a, np.float32(-1), np.float32(1))
        targets = np.empty(len(self.joints), np.float32)
        targets[control] = value
        targets[mimic] = targets[mimic_control] * multiplier + offset
        self._step = 0
        self._target_qpos = torch.from_numpy(targets)[None]
        _write_drive_targets(self.joints, targets)


@dataclasses.dataclass
class LeanMimicGripperControllerConfig(PDJointPosMimicControllerConfig):
    controller_cls = LeanMimicGripperController


def _one_cpu_env(controller) -> bool:
    return not controller.scene.gpu_sim_enabled and controller.scene.num_envs == 1


def _write_drive_targets(joints, targets: np.ndarray):
    """(1, dof) or (dof,) joint targets onto the physx joints: ManiSkill's `set_joint_drive_targets`
    without its per-joint tensor conversions and checks (the same float32 values)."""
    for joint, value in zip(joints, np.asarray(targets, np.float32).reshape(-1)):
        joint._objs[0].drive_target = value[None]


class AOTFloatingPandaGripper(FloatingPandaGripper):
    """ManiSkill's flying Panda gripper (same uid, URDF, drives and control modes) with the lean
    `pd_ee_delta_pose` root and finger controllers, and a NaN check on the action tensor itself (ManiSkill's
    `np.isnan` on a torch tensor goes through numpy's deprecated `__array_wrap__` every step)."""

    @property
    def _controller_configs(self):
        configs = super()._controller_configs
        ee = configs["pd_ee_delta_pose"]
        ee["root"] = _as(LeanEEDeltaPoseControllerConfig, ee["root"])
        ee["gripper"] = _as(LeanMimicGripperControllerConfig, ee["gripper"])
        return configs

    def set_action(self, action):
        if not self.scene.gpu_sim_enabled and torch.isnan(torch.as_tensor(action)).any():
            raise ValueError("Action cannot be NaN. Environment received:", action)
        self.controller.set_action(action)


def _as(config_cls, config):
    """A copy of controller config `config` as `config_cls` (a subclass naming the lean controller)."""
    return config_cls(**{f.name: getattr(config, f.name) for f in dataclasses.fields(config)})
