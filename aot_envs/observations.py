"""Observation modes, their gymnasium spaces and the fixed-length AOT vector.

Every mode shares the agent's state; the modes differ in what they add (DESIGN.md, "Baselines"):

| key | shape | modes | meaning |
|---|---|---|---|
| `tcp_pose` | (7,) | all | TCP position (m) and quaternion (w, x, y, z), world |
| `tcp_velocity` | (6,) | all | TCP linear (m/s) and angular (rad/s) velocity, world |
| `gripper_opening` | (1,) | all | distance between the fingers, m |
| `finger_contact` | (2,) | all | left / right finger touching anything but the gripper itself (0 or 1) |
| `cloud_initial` | (N, 3) | all | the object at 0% of the target joint, world, m |
| `cloud_final` | (N, 3) | all | the object at 100% of the target joint, world, m |
| `cloud_valid` | (2,) | all | 1 where the cloud is real, 0 where the crop was empty (then the cloud is zeros) |
| `camera_eye` | (3,) | all | position of the goal clouds' camera, world, m (a calibrated camera: it tells what each view could see) |
| `joint_type` | (2,) | raw_jp | one-hot (revolute, prismatic) |
| `joint_axis` | (3,) | raw_jp | unit axis / direction, world |
| `joint_pivot` | (3,) | raw_jp | a point on the axis, world, m (the joint origin for prismatic joints) |
| `joint_limits` | (2,) | raw_jp | lower, upper (rad or m, after scaling) |
| `part_pose` | (7,) | raw_jp | the moving link's pose (position, quaternion w x y z), world |
| `aot` | (D,) | aot_gt, aot | the AOT vector (`aot_vector_layout`); in `aot`, zeros where `cloud_valid` is 0 (nothing to perceive) |

Values are clipped into the spaces' finite bounds (a gripper flown beyond `WORKSPACE_M` reads as
being on its border), so every observation is inside its space.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

OBS_MODES = ("raw", "raw_jp", "aot_gt", "aot")
"""Valid `obs_mode` values of `gym.make("AOT/...")`."""

WORKSPACE_M = 5.0
"""Positions are bounded by ±this, metres."""
MAX_LINEAR_SPEED = 10.0
MAX_ANGULAR_SPEED = 50.0
MAX_GRIPPER_OPENING = 0.1
AOT_BOUND = 10.0
"""Bound of every AOT-vector entry (parameters are metres or radians, well inside this)."""
JOINT_LIMIT_BOUND = 4 * np.pi

JOINT_TYPES = ("revolute", "prismatic")


def check_obs_mode(obs_mode: str) -> None:
    if obs_mode not in OBS_MODES:
        raise ValueError(f"unknown obs_mode {obs_mode!r}; valid obs modes: {', '.join(OBS_MODES)}")


def _box(low: float, high: float, shape: tuple[int, ...]) -> gym.spaces.Box:
    return gym.spaces.Box(np.float32(low), np.float32(high), shape=shape, dtype=np.float32)


def observation_space(obs_mode: str, num_points: int, aot_dim: int | None = None) -> gym.spaces.Dict:
    """The unbatched observation space of a mode; `aot_dim` is needed for `aot_gt` and `aot`."""
    check_obs_mode(obs_mode)
    w = WORKSPACE_M
    spaces: dict[str, gym.Space] = {
        "tcp_pose": gym.spaces.Box(
            np.array([-w] * 3 + [-1] * 4, np.float32), np.array([w] * 3 + [1] * 4, np.float32), dtype=np.float32
        ),
        "tcp_velocity": gym.spaces.Box(
            np.array([-MAX_LINEAR_SPEED] * 3 + [-MAX_ANGULAR_SPEED] * 3, np.float32),
            np.array([MAX_LINEAR_SPEED] * 3 + [MAX_ANGULAR_SPEED] * 3, np.float32), dtype=np.float32,
        ),
        "gripper_opening": _box(0, MAX_GRIPPER_OPENING, (1,)),
        "finger_contact": _box(0, 1, (2,)),
        "cloud_initial": _box(-w, w, (num_points, 3)),
        "cloud_final": _box(-w, w, (num_points, 3)),
        "cloud_valid": _box(0, 1, (2,)),
        "camera_eye": _box(-w, w, (3,)),
    }
    if obs_mode == "raw_jp":
        spaces |= {
            "joint_type": _box(0, 1, (2,)),
            "joint_axis": _box(-1, 1, (3,)),
            "joint_pivot": _box(-w, w, (3,)),
            "joint_limits": _box(-JOINT_LIMIT_BOUND, JOINT_LIMIT_BOUND, (2,)),
            "part_pose": gym.spaces.Box(
                np.array([-w] * 3 + [-1] * 4, np.float32), np.array([w] * 3 + [1] * 4, np.float32), dtype=np.float32
            ),
        }
    if obs_mode in ("aot_gt", "aot"):
        if aot_dim is None:
            raise ValueError(f"obs_mode {obs_mode!r} needs the AOT vector length (aot_vector_layout().dim)")
        spaces["aot"] = _box(-AOT_BOUND, AOT_BOUND, (aot_dim,))
    return gym.spaces.Dict(spaces)


def clip_to_space(obs: dict[str, np.ndarray], space: gym.spaces.Dict,
                  keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """Cast to float32, replace non-finite values by 0 and clip into the space's bounds; only `keys`
    (keys of the space) when given, else every key of the space."""
    out = {}
    for key in space.spaces if keys is None else keys:
        sub = space.spaces[key]
        x = np.asarray(obs[key], dtype=np.float32).reshape(sub.shape)
        finite = np.isfinite(x)
        if not finite.all():  # rare: only then pay for the masked copy
            x = np.where(finite, x, np.float32(0))
        out[key] = np.clip(x, sub.low, sub.high)  # float32 bounds: a new float32 array
    return out


# --------------------------------------------------------------------------------------------- #
# The AOT vector
# --------------------------------------------------------------------------------------------- #
@dataclass(frozen=True)
class AOTVectorLayout:
    """Fixed-length encoding of one geometric AOT (the grasped part) and one kinematic AOT (its joint).

    Layout, in order: geometric template one-hot (`len(geometric)`), its parameters zero-padded to
    `max_params` (in the template's `param_names` order), its pose `M` as position (3) and the first
    two columns of the rotation (6); kinematic one-hot (revolute, prismatic), axis (3), pivot (3),
    limits (lower, upper).
    """

    geometric: tuple[str, ...]
    """Geometric template names in `aot_core.template_id` order."""
    max_params: int

    @property
    def dim(self) -> int:
        return len(self.geometric) + self.max_params + 9 + len(JOINT_TYPES) + 8


def aot_vector_layout() -> AOTVectorLayout:
    """The layout built from `aot_core`'s registry (stable ids, so the vector is stable)."""
    try:
        import aot_core
    except ImportError as e:  # pragma: no cover - depends on the checkout's state
        raise ImportError(f"the AOT vector needs the aot_core package ({e}); install the repo with `make setup`") from e
    names = sorted(aot_core.names(kind="geometric"), key=aot_core.template_id)
    max_params = max(aot_core.get(n).num_params for n in names)
    return AOTVectorLayout(tuple(names), max_params)


def encode_aot(
    layout: AOTVectorLayout, template: str, params: np.ndarray, pose: np.ndarray,
    joint_type: str, axis: np.ndarray, pivot: np.ndarray, limits: np.ndarray,
) -> np.ndarray:
    """One AOT vector: (layout.dim,) float32.

    params: (num_params,); pose: (4, 4) world pose `M` of the geometric AOT; axis, pivot: (3,) world;
    limits: (2,) lower, upper.
    """
    if template not in layout.geometric:
        raise ValueError(f"unknown geometric template {template!r}; valid: {', '.join(layout.geometric)}")
    params = np.asarray(params, np.float32).reshape(-1)
    if len(params) > layout.max_params:
        raise ValueError(f"{template} has {len(params)} parameters, more than the layout's {layout.max_params}")
    one_hot = np.zeros(len(layout.geometric), np.float32)
    one_hot[layout.geometric.index(template)] = 1
    padded = np.zeros(layout.max_params, np.float32)
    padded[: len(params)] = params
    pose = np.asarray(pose, np.float32)
    kin = np.zeros(len(JOINT_TYPES), np.float32)
    kin[JOINT_TYPES.index(joint_type)] = 1
    vec = np.concatenate([
        one_hot, padded, pose[:3, 3], pose[:3, 0], pose[:3, 1], kin,
        np.asarray(axis, np.float32), np.asarray(pivot, np.float32), np.asarray(limits, np.float32),
    ])
    return np.clip(vec, -AOT_BOUND, AOT_BOUND).astype(np.float32)


def decode_aot(layout: AOTVectorLayout, vec: np.ndarray) -> dict:
    """Inverse of `encode_aot` (parameters come back zero-padded to `max_params`)."""
    vec = np.asarray(vec, np.float32)
    g = len(layout.geometric)
    i = 0
    template = layout.geometric[int(np.argmax(vec[:g]))]
    i += g
    params = vec[i:i + layout.max_params]
    i += layout.max_params
    pos, c0, c1 = vec[i:i + 3], vec[i + 3:i + 6], vec[i + 6:i + 9]
    i += 9
    c0 = c0 / max(np.linalg.norm(c0), 1e-9)
    c1 = c1 - c0 * (c0 @ c1)
    c1 = c1 / max(np.linalg.norm(c1), 1e-9)
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = c0, c1, np.cross(c0, c1), pos
    joint_type = JOINT_TYPES[int(np.argmax(vec[i:i + 2]))]
    i += 2
    return dict(template=template, params=params, pose=pose, joint_type=joint_type,
                axis=vec[i:i + 3], pivot=vec[i + 3:i + 6], limits=vec[i + 6:i + 8])
