"""The shared interaction controller: from a grasp pose and a kinematic model to the env's actions.

Both the oracle and AOTNet's policy drive the gripper with this one class, so that their success
rates differ only by what they perceive. Its inputs are only:

- a grasp pose `M_g` (4x4, world): the TCP pose at the grasp, TCP z = approach direction (into the
  part), TCP y = the direction the fingers close along;
- a `KinematicModel`: revolute (axis, pivot) or prismatic (direction), with the joint's travel;
- the env observation of each step (`tcp_pose`, `gripper_opening`, `finger_contact`).

It never reads simulator state. Its stages:

1. `pregrasp`: move to `pregrasp_distance` behind the grasp along the approach direction, open;
2. `approach`: move onto the grasp;
3. `close`: close the fingers for `close_steps`;
4. `open`: move along the force direction. The part's travel is estimated from the TCP (the angle
   about the axis, or the distance along the direction; for a grasp within `orientation_radius` of
   a revolute axis, the TCP's own turn about it), and the next target is the grasp pose
   carried `step` further along the joint, so a revolute part is followed on its arc ("re-grounding"
   the force direction every step); the target is compliant: it sits `radial_compliance` of the way
   from the model's path to the TCP's own, so a pivot estimated a few cm off does not pull the grip
   off the part;
5. slips (no finger contact, or the fingers closed on nothing, for `slip_steps` steps, or a part held
   for `stall_steps` without `stall_progress_m` of progress: it is not following) send it back
   to `pregrasp` with the grasp carried to where the part was last held (at most `max_regrasps`);
   if that regrasp closes on nothing, it is tried once where the TCP last held the part (when that
   is `hand_model_disagreement_m` away: the model is off), and then the part is presumed to have
   fallen or sprung back when let go, and the next one goes to the initial grasp. A grasp that
   lost the part twice without moving it `fallback_progress_m` is not retried again: the next of
   the `fallbacks`, if any, is tried instead, carried to where the part is (one failure can be
   chance, a nudge on the approach);
6. `done` once the estimated travel reaches `goal_fraction` of the joint's travel while holding the
   part (`prismatic_goal_fraction` for a pinched slide, whose limit ends it; a part dragged with
   closed fingers, which slide along it, is dragged to the episode's end: `hook_goal_fraction`): it
   holds still.

`mode="press"` is for buttons with a few millimetres of travel: fingers closed, the TCP pushes
through the grasp point along the force direction by `press_depth_factor` times the travel.
`mode="hook"` is for a handle no pinch reaches, and for pushing a small lever that no pinch can turn
(`agents.oracle.ground_grasps`): fingers closed, the TCP goes to the grasp point (behind an edge or
a lever's end) and drags it along the force direction; it holds the part while a finger touches it.

ManiSkill's `pd_ee_delta_pose` action is (dx, dy, dz, rx, ry, rz, gripper) in [-1, 1]: 1 = 0.1 m
of translation (world axes), rotation 1 = 0.1 rad about world axes but with the sign inverted
(ManiSkill scales it by `rot_lower = -0.1`), gripper -1 closed, 1 open. The controller lags: a full
0.1 m command moves the TCP about 4 cm in one step, hence the `gain` on the position error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ACTION_DIM = 7
"""(dx, dy, dz, rx, ry, rz, gripper), see the module docstring."""
POS_SCALE = 0.1
"""Metres of TCP translation per unit of action."""
ROT_SCALE = -0.1
"""Radians of TCP rotation per unit of action (negative: ManiSkill's sign inversion)."""
MIN_LEVER_M = 0.05
"""Revolute travel and arc length convert at a radius of at least this (a grasp at the hub turns the part)."""
MAX_SAG_LEAD_RAD = 0.5
"""The largest lead angle whose chord `InteractionController._compliant_target` corrects for."""


@dataclass(frozen=True)
class KinematicModel:
    """A joint in the world frame. Positive motion (about `axis`, right-handed, or along it) opens."""

    joint_type: str
    """`revolute` or `prismatic`."""
    axis: np.ndarray
    """(3,) unit axis (revolute) or direction of opening (prismatic), world."""
    pivot: np.ndarray
    """(3,) a point on the revolute axis, world (ignored for prismatic)."""
    travel: float
    """Range of the joint from closed to fully open: radians or metres."""

    def __post_init__(self):
        if self.joint_type not in ("revolute", "prismatic"):
            raise ValueError(f"joint_type must be 'revolute' or 'prismatic', got {self.joint_type!r}")
        axis = np.asarray(self.axis, np.float64)
        n = np.linalg.norm(axis)
        if not np.isfinite(axis).all() or n < 1e-8:
            raise ValueError(f"kinematic axis must be a finite non-zero 3-vector, got {self.axis}")
        object.__setattr__(self, "axis", axis / n)
        object.__setattr__(self, "pivot", np.asarray(self.pivot, np.float64))
        if not (np.isfinite(self.travel) and self.travel > 0):
            raise ValueError(f"kinematic travel must be positive, got {self.travel}")

    def radius(self, point: np.ndarray) -> float:
        """Distance of a point (3,) from the revolute axis, m: its leverage (0 for a prismatic joint)."""
        if self.joint_type != "revolute":
            return 0.0
        return float(np.linalg.norm(np.cross(self.axis, np.asarray(point, np.float64) - self.pivot)))

    def carry(self, pose: np.ndarray, amount: float) -> np.ndarray:
        """A pose moved rigidly with the part by `amount` (rad or m) of joint travel: (4, 4)."""
        out = np.array(pose, np.float64)
        if self.joint_type == "prismatic":
            out[:3, 3] += amount * self.axis
            return out
        rot = rotation_about(self.axis, amount)
        out[:3, :3] = rot @ out[:3, :3]
        out[:3, 3] = rot @ (out[:3, 3] - self.pivot) + self.pivot
        return out

    def travel_of(self, start: np.ndarray, point: np.ndarray) -> float:
        """How far the part has moved if a point rigidly attached to it went from `start` to `point`."""
        if self.joint_type == "prismatic":
            return float((point - start) @ self.axis)
        a = start - self.pivot
        b = point - self.pivot
        a = a - (a @ self.axis) * self.axis
        b = b - (b @ self.axis) * self.axis
        if np.linalg.norm(a) < 1e-6 or np.linalg.norm(b) < 1e-6:
            return 0.0
        return float(np.arctan2(np.cross(a, b) @ self.axis, a @ b))

    def rotation_travel(self, start: np.ndarray, rot: np.ndarray) -> float:
        """How far a revolute part has turned if a frame rigidly attached to it went from rotation
        `start` (3, 3) to `rot` (3, 3): the turn about the axis, rad."""
        return float(rotation_log(rot @ start.T) @ self.axis)

    def force_direction(self, point: np.ndarray) -> np.ndarray:
        """(3,) unit direction a point of the part moves in when the joint opens."""
        if self.joint_type == "prismatic":
            return self.axis
        d = np.cross(self.axis, point - self.pivot)
        n = np.linalg.norm(d)
        return d / n if n > 1e-9 else np.zeros(3)


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix: (3, 3)."""
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternion to a (3, 3) rotation."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation_log(rot: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of a (3, 3) rotation."""
    cos = np.clip((np.trace(rot) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-6:
        return np.zeros(3)
    v = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if np.pi - angle < 1e-4:  # near pi: use the symmetric part
        axis = np.sqrt(np.maximum((np.diag(rot) + 1) / 2, 0))
        axis *= np.sign(v + 1e-12)
        return axis / np.linalg.norm(axis) * angle
    return v / (2 * np.sin(angle)) * angle


def _checked_grasp(grasp, mode: str) -> np.ndarray:
    """A grasp pose as a finite (4, 4) float64 array, with a valid mode."""
    if mode not in ("grasp", "press", "hook"):
        raise ValueError(f"mode must be 'grasp', 'press' or 'hook', got {mode!r}")
    grasp = np.asarray(grasp, np.float64)
    if grasp.shape != (4, 4) or not np.isfinite(grasp).all():
        raise ValueError("grasp must be a finite (4, 4) pose")
    return grasp


def tcp_matrix(obs: dict) -> np.ndarray:
    """The TCP pose of an observation as a (4, 4) matrix."""
    pose = np.asarray(obs["tcp_pose"], np.float64).reshape(-1)
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(pose[3:7])
    m[:3, 3] = pose[:3]
    return m


@dataclass
class ControllerConfig:
    pregrasp_distance: float = 0.10
    """Metres behind the grasp (along -approach) where the approach starts."""
    approach_overshoot: float = 0.01
    """The approach target is this far past the grasp point, so the fingers wrap the part."""
    position_tolerance: float = 0.012
    rotation_tolerance: float = 0.12
    gain: float = 1.0
    """Action per unit of (error / POS_SCALE)."""
    max_move_steps: int = 40
    """Steps allowed to reach the pre-grasp or the grasp before moving on."""
    close_steps: int = 8
    step: float = 0.08
    """Lead of the opening target along the joint, m of arc (converted to rad for revolute joints)."""
    goal_fraction: float = 1.1
    """Stop when the estimated travel reaches this fraction of the joint's travel. Past 1: the estimate
    from the TCP runs ahead of the part when the grip twists or slides, and the joint's limit stops
    the part anyway."""
    hook_goal_fraction: float = float("inf")
    """The same for a dragged part (`mode="hook"`): none, it is dragged until the episode ends. Closed
    fingers slide along what they drag, so the TCP's estimate says little of the part's travel (a knob
    dragged by its face turned 0.65 of it; a toggle pushed at its end stood at 47% when the hand's
    turn, by which travel is read near an axis, reached twice the toggle's travel); the joint's limit
    stops the part."""
    prismatic_goal_fraction: float = 2.0
    """The same for a pinched prismatic part: a travel perceived from two clouds can come out short (a
    drawer that hides its own front: 0.17 m for 0.37), and a slide's limit stops the part where it
    ends, so the pull goes on past a short estimate."""
    slip_steps: int = 4
    empty_grip_width: float = 0.004
    """Fingers closer than this (m) hold nothing."""
    max_regrasps: int = 3
    orientation_radius: float = 0.04
    """A revolute grasp nearer the axis than this (m) measures travel from the TCP's turn, not its arc."""
    press_depth_factor: float = 2.0
    """A press pushes this many times the travel past the grasp point."""
    fallback_progress_m: float = 0.02
    """A grasp that loses the part twice before moving it this far (m of arc at the grasp) is replaced
    by the next fallback grasp."""
    hand_model_disagreement_m: float = 0.02
    """A regrasp carried along the model that closes on nothing, this far from where the TCP last held
    the part, is tried once more at the TCP's position before the part is presumed to have sprung back."""
    stall_steps: int = 20
    """A part held for this many steps without `stall_progress_m` of progress is not following: the
    grasp counts as slipped."""
    stall_progress_m: float = 0.01
    """Progress (m of arc at the grasp) that resets the stall count."""
    radial_compliance: float = 0.5
    """How far the opening target follows the TCP's own path rather than the model's (0: the model's
    path, rigid; 1: the TCP's); see `InteractionController._compliant_target`."""


@dataclass
class InteractionController:
    """Stateful controller for one episode: call `act(obs)` each step (see the module docstring)."""

    grasp: np.ndarray
    kinematics: KinematicModel
    mode: str = "grasp"
    """`grasp` (pinch and pull), `press` (buttons) or `hook` (drag an edge with closed fingers)."""
    config: ControllerConfig = field(default_factory=ControllerConfig)
    fallbacks: list = field(default_factory=list)
    """Other grasps to try, in order, as (pose (4, 4), mode) at the part's initial state, when one fails
    before moving the part (see the module docstring, 5)."""

    def __post_init__(self):
        self.grasp = _checked_grasp(self.grasp, self.mode)
        self.fallbacks = [(_checked_grasp(g, m), m) for g, m in self.fallbacks]
        self.fallbacks_used = 0
        self._idle_failures = 0  # failures of the current grasp that did not move the part
        self.stage = "pregrasp"
        self.stage_steps = 0
        self.regrasps = 0
        self._grasp0 = self.grasp.copy()
        self._held_at = None  # TCP position when the part was grasped
        self._held_rot = np.eye(3)  # and its rotation
        self._travel_at_grasp = 0.0
        self._travel = 0.0
        self._slip = 0
        self._last_held_position = None  # the TCP's position when it last held the part
        self._stall_travel, self._stall_step = 0.0, 0  # the travel at the open stage's last progress, and when

    # -------------------------------------------------------------------------------------- #
    @property
    def done(self) -> bool:
        return self.stage == "done"

    @property
    def estimated_travel(self) -> float:
        """Joint travel so far, estimated from the TCP while holding the part (rad or m)."""
        return self._travel

    def _pick_symmetric_grasp(self, tcp: np.ndarray):
        """A parallel gripper is symmetric under a half turn about its approach axis: take the
        variant of the grasp nearer the current TCP orientation."""
        flipped = self.grasp.copy()
        flipped[:3, :2] *= -1
        angle = lambda g: np.linalg.norm(rotation_log(g[:3, :3] @ tcp[:3, :3].T))
        if angle(flipped) < angle(self.grasp):
            self.grasp = flipped
            self._grasp0[:3, :2] *= -1  # the half turn commutes with carrying the pose along the joint

    def _try_next_grasp(self, tcp: np.ndarray) -> np.ndarray:
        """Switch to the next fallback grasp, carried to the part's estimated travel; the action
        that backs off to approach it."""
        grasp, self.mode = self.fallbacks.pop(0)
        self.fallbacks_used += 1
        self._idle_failures = 0
        self._grasp0 = grasp.copy()
        self.grasp = self.kinematics.carry(grasp, self._travel)
        self._pick_symmetric_grasp(tcp)
        self._set_stage("pregrasp")
        return self._move_to(tcp, self._offset(tcp, -self.config.pregrasp_distance), 1.0)

    def _arc_m(self, travel: float) -> float:
        """Joint travel (rad or m) as metres moved at the grasp."""
        if self.kinematics.joint_type == "revolute":
            travel *= max(self.kinematics.radius(self._grasp0[:3, 3]), MIN_LEVER_M)
        return abs(travel)

    def _goal(self) -> float:
        if self.mode == "hook":
            fraction = self.config.hook_goal_fraction
        elif self.kinematics.joint_type == "prismatic":
            fraction = self.config.prismatic_goal_fraction
        else:
            fraction = self.config.goal_fraction
        return fraction * self.kinematics.travel

    def _set_stage(self, stage: str):
        self.stage, self.stage_steps = stage, 0

    def _move_to(self, tcp: np.ndarray, target: np.ndarray, gripper: float) -> np.ndarray:
        pos_err = target[:3, 3] - tcp[:3, 3]
        rot_err = rotation_log(target[:3, :3] @ tcp[:3, :3].T)
        a = np.zeros(ACTION_DIM, np.float32)
        a[:3] = np.clip(self.config.gain * pos_err / POS_SCALE, -1, 1)
        r = rot_err / ROT_SCALE
        n = np.linalg.norm(r)
        a[3:6] = r / n if n > 1 else r
        a[6] = gripper
        return a

    def _reached(self, tcp: np.ndarray, target: np.ndarray, tol: float | None = None) -> bool:
        pos = np.linalg.norm(target[:3, 3] - tcp[:3, 3]) < (tol or self.config.position_tolerance)
        rot = np.linalg.norm(rotation_log(target[:3, :3] @ tcp[:3, :3].T)) < self.config.rotation_tolerance
        return bool(pos and rot)

    def _offset(self, pose: np.ndarray, along_approach: float) -> np.ndarray:
        out = pose.copy()
        out[:3, 3] += along_approach * pose[:3, 2]
        return out

    def _closed_on_nothing(self, obs: dict) -> bool:
        return float(np.asarray(obs["gripper_opening"]).reshape(-1)[0]) <= self.config.empty_grip_width

    def _holding(self, obs: dict) -> bool:
        contact = np.asarray(obs["finger_contact"]).reshape(-1)
        width = float(np.asarray(obs["gripper_opening"]).reshape(-1)[0])
        if self.mode != "grasp":
            return bool(contact.any())
        return bool(contact.any()) and width > self.config.empty_grip_width

    # -------------------------------------------------------------------------------------- #
    def act(self, obs: dict) -> np.ndarray:
        """The next action, (7,) float32 in [-1, 1]."""
        tcp = tcp_matrix(obs)
        if self.stage == "pregrasp" and self.stage_steps == 0 and self.regrasps == 0:
            self._pick_symmetric_grasp(tcp)
        self.stage_steps += 1
        closed = self.mode != "grasp"
        open_gripper = -1.0 if closed else 1.0
        cfg = self.config

        if self.stage == "pregrasp":
            target = self._offset(self.grasp, -cfg.pregrasp_distance)
            if self._reached(tcp, target) or self.stage_steps > cfg.max_move_steps:
                self._set_stage("approach")
            return self._move_to(tcp, target, open_gripper)

        if self.stage == "approach":
            depth = cfg.approach_overshoot if self.mode == "grasp" else 0.0
            target = self._offset(self.grasp, depth)
            if self.mode == "press":
                self._set_stage("open")
                self._held_at = self.grasp[:3, 3].copy()
                return self._move_to(tcp, target, -1.0)
            if self._reached(tcp, target, tol=cfg.position_tolerance / 2) or self.stage_steps > cfg.max_move_steps // 2:
                self._set_stage("close" if self.mode == "grasp" else "open")
                if self.mode == "hook":
                    self._held_at, self._held_rot = tcp[:3, 3].copy(), tcp[:3, :3].copy()
                    self._travel_at_grasp = self._travel
            return self._move_to(tcp, target, open_gripper)

        if self.stage == "close":
            if self.stage_steps >= cfg.close_steps and self._closed_on_nothing(obs) and self._travel > 0 \
                    and self.regrasps < cfg.max_regrasps:
                self.regrasps += 1
                held = self._last_held_position
                self._last_held_position = None
                if held is not None and np.linalg.norm(held - self.grasp[:3, 3]) > cfg.hand_model_disagreement_m:
                    # The regrasp carried along the model found nothing where the hand last held
                    # the part somewhere else: the model is off (a pivot a few cm out). Try there once.
                    self.grasp[:3, 3] = held
                    self._set_stage("pregrasp")
                    return self._move_to(tcp, self._offset(tcp, -cfg.pregrasp_distance), 1.0)
                # Found nothing where the part was last held: it fell or sprang back when let go.
                # Grasp it where it started.
                self._travel = self._travel_at_grasp = self._last_travel_held = 0.0
                self.grasp = self._grasp0.copy()
                self._set_stage("pregrasp")
                return self._move_to(tcp, self._offset(tcp, -cfg.pregrasp_distance), 1.0)
            if self.stage_steps >= cfg.close_steps:
                self._set_stage("open")
                self._held_at, self._held_rot = tcp[:3, 3].copy(), tcp[:3, :3].copy()
                self._travel_at_grasp = self._travel
                self._slip = 0
            return self._move_to(tcp, self._offset(self.grasp, cfg.approach_overshoot), -1.0)

        if self.stage == "open":
            return self._act_open(obs, tcp)

        # done: hold the pose and the grip
        return self._move_to(tcp, tcp, -1.0)

    def _act_open(self, obs: dict, tcp: np.ndarray) -> np.ndarray:
        cfg, kin = self.config, self.kinematics
        if self.mode == "press":
            depth = cfg.press_depth_factor * kin.travel
            target = self._offset(self.grasp, 0.0)
            target[:3, 3] += depth * kin.force_direction(self.grasp[:3, 3])
            self._travel = min(kin.travel, max(0.0, (tcp[:3, 3] - self.grasp[:3, 3]) @ kin.force_direction(self.grasp[:3, 3])))
            if self._reached(tcp, target, tol=0.002) or self.stage_steps > cfg.max_move_steps:
                self._set_stage("done")
            return self._move_to(tcp, target, -1.0)

        self._travel = self._travel_at_grasp + self._travel_since_grasp(tcp)
        holding = self._holding(obs)
        if self._travel >= self._goal() and holding:
            # (Only while holding: an empty hand near a revolute axis sweeps a large angle in a few
            # steps, and that is not the part's travel.)
            self._set_stage("done")
            return self._move_to(tcp, tcp, -1.0)
        if self.stage_steps == 1 or self._arc_m(self._travel - self._stall_travel) >= cfg.stall_progress_m:
            self._stall_travel, self._stall_step = self._travel, self.stage_steps
        # Held but not following (a pinch of a door's top edge that the door will not follow): a slip.
        stalled = holding and self.stage_steps - self._stall_step >= cfg.stall_steps
        if holding and not stalled:
            self._slip = 0
        else:
            self._slip = cfg.slip_steps if stalled else self._slip + 1
            if self._slip >= cfg.slip_steps and self.regrasps < cfg.max_regrasps:
                # Back off and grasp the part where it was last held; a grasp that failed twice
                # without moving the part gives way to the next fallback.
                self.regrasps += 1
                self._travel = self._last_held_travel()
                if self._arc_m(self._travel - self._travel_at_grasp) >= cfg.fallback_progress_m:
                    self._idle_failures = 0
                elif self._idle_failures >= 1 and self.fallbacks:
                    return self._try_next_grasp(tcp)
                else:
                    self._idle_failures += 1
                self.grasp = kin.carry(self._grasp0, self._travel)
                self._set_stage("pregrasp")
                return self._move_to(tcp, self._offset(tcp, -cfg.pregrasp_distance), 1.0 if self.mode == "grasp" else -1.0)
        lead = cfg.step
        if kin.joint_type == "revolute":
            lead = cfg.step / max(kin.radius(tcp[:3, 3]), MIN_LEVER_M)
        target = kin.carry(self._grasp0, self._travel + lead)
        target[:3, 3] = self._compliant_target(tcp[:3, 3], target[:3, 3], lead)
        if holding:
            self._last_travel_held, self._last_held_position = self._travel, tcp[:3, 3].copy()
        return self._move_to(tcp, target, -1.0)

    def _compliant_target(self, tcp_position: np.ndarray, model_target: np.ndarray, lead: float) -> np.ndarray:
        """The next opening position (3,): `model_target` (on the model's path), moved
        `radial_compliance` of the way to where the TCP's own path leads, i.e. the TCP carried `lead`
        along the joint. An estimated pivot a few cm off (or an axis a few degrees off) makes the
        model's path cross the part's real one, and a rigid target then pulls the grip off the part
        sideways; following the TCP part of the way lets the part's hinge or rails set the path.

        For a revolute joint the TCP's path is its circle about the axis; that target's radius is
        divided by cos(lead / 2), which halves how deep the straight move to it cuts inside the arc
        (a target on the circle would shrink the radius a little every step). The lead is capped at
        `MAX_SAG_LEAD_RAD` there: near the axis the lead is a large angle (1.6 rad at 5 cm), and
        the full correction would push the grip outwards off a lever's end.
        """
        kin, c = self.kinematics, self.config.radial_compliance
        if kin.joint_type == "prismatic":
            return (1 - c) * model_target + c * (tcp_position + lead * kin.axis)
        v = tcp_position - kin.pivot
        along = (v @ kin.axis) * kin.axis
        radial = rotation_about(kin.axis, lead) @ (v - along)
        r_tcp = np.linalg.norm(radial)
        if r_tcp < 1e-6:
            return model_target
        r = c * r_tcp + (1 - c) * kin.radius(model_target)
        return kin.pivot + along + radial / r_tcp * r / np.cos(min(lead, MAX_SAG_LEAD_RAD) / 2)

    def _travel_since_grasp(self, tcp: np.ndarray) -> float:
        """Joint travel since the grasp, from the TCP: its angle about the axis (or its distance along
        it), or for a grasp near a revolute axis (`orientation_radius`), where the TCP barely moves,
        its turn about the axis."""
        kin = self.kinematics
        if kin.joint_type == "revolute" and kin.radius(self._held_at) < self.config.orientation_radius:
            return kin.rotation_travel(self._held_rot, tcp[:3, :3])
        return kin.travel_of(self._held_at, tcp[:3, 3])

    def _last_held_travel(self) -> float:
        return float(getattr(self, "_last_travel_held", self._travel_at_grasp))
