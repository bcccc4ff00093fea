"""Static friction for the target joint: a part stays where it is left, even against its own weight.

PhysX joint friction is a coefficient times the joint's constraint load, and the passive drive of
`loading.load_articulation` only damps, so without this module a part whose 0% is not at rest
under gravity opens by itself (`bench/untouched_drift.py`, before session 21: procedural windows
that tilted open 4-10% in 3 s, the dev bucket 100448 whose upright handle fell to 47%). A policy
that plans its grasp on the initial cloud then closes on air. Real hinges and slides hold such parts by friction; this module adds that friction.

The model is stick-slip (a spring to an anchor that drags along once stretched):
- the target joint's drive pulls towards an anchor with stiffness `effort / slip`;
- each control step the anchor is clipped to within `slip` of the joint's position, so a load under
  `effort` stretches the spring less than `slip` and the part stands still (no creep), while a
  larger load (a gripper's pull) drags the anchor along against a constant `effort`, as Coulomb
  friction would;
- the drive's force limit is `effort` plus the passive damping at the current speed, so the
  damping of `load_articulation` still acts on top.

`effort` is `PhysicsConfig.hold_margin` times the part's gravity load at rest in the opening
direction (PhysX's generalized gravity force, which counts the frozen children too), capped at
`hold_max_force_n` at the part's reach. A part that is at rest at 0% already (a door on a vertical
hinge, a drawer, a sash that gravity closes) gets no hold, and its physics is unchanged.

CPU sim only: the GPU backend has no per-articulation gravity query here, so there `for_object`
returns None and parts behave as before (documented in `docs/tasks.md`).
"""

from __future__ import annotations

from dataclasses import dataclass

from aot_envs.assets.loading import LoadedObject, PhysicsConfig
from aot_envs.assets.partnet_mobility import PRISMATIC


def rest_gravity_load(obj: LoadedObject) -> float:
    """Generalized gravity force on the target joint at its current pose, in the opening direction
    (N for prismatic, N m for revolute; > 0 means gravity opens the part). CPU sim, one sub-scene."""
    art = obj.articulation._objs[0]
    # compute_passive_force returns the force that cancels gravity, so gravity itself is its negative.
    return -float(art.compute_passive_force(gravity=True, coriolis_and_centrifugal=False)[obj.joint_index])


@dataclass
class JointHold:
    """The stick-slip hold of one loaded target joint (see the module docstring)."""

    obj: LoadedObject
    effort: float
    """Largest load the hold resists without slipping (N or N m)."""
    slip: float
    """How far (joint units) the spring stretches at `effort` before its anchor drags along."""
    anchor: float = 0.0

    def reset(self) -> None:
        """Anchor at the joint's current position (call after every teleport of the joint)."""
        self.anchor = float(self.obj.articulation.qpos[0, self.obj.joint_index])
        self._apply(0.0)

    def update(self) -> None:
        """Once per control step, before the physics runs: drag the anchor, refresh the drive."""
        i = self.obj.joint_index
        q = float(self.obj.articulation.qpos[0, i])
        self.anchor = min(max(self.anchor, q - self.slip), q + self.slip)
        self._apply(abs(float(self.obj.articulation.qvel[0, i])))

    def _apply(self, speed: float) -> None:
        joint = self.obj.joint._objs[0]
        damping = self.obj.passive_damping
        joint.set_drive_properties(self.effort / self.slip, damping, force_limit=self.effort + damping * speed)
        joint.set_drive_target(self.anchor)


def for_object(obj: LoadedObject, physics: PhysicsConfig = PhysicsConfig(), *, gpu: bool = False) -> JointHold | None:
    """The hold for `obj`'s target joint at its rest pose, or None where none is needed (or on the GPU)."""
    if gpu:
        return None
    load = rest_gravity_load(obj)
    if load < physics.hold_min_load or physics.hold_margin <= 0:
        return None
    lever = 1.0 if obj.instance.joint_kind == PRISMATIC else max(obj.reach, 0.02)
    effort = min(physics.hold_margin * load, physics.hold_max_force_n * lever)
    hold = JointHold(obj, effort=effort, slip=physics.hold_slip_fraction * obj.range)
    hold.reset()
    return hold
