"""The one task class of the suite: open a target joint of an articulated object with a flying gripper.

All 17 tasks of `aot_envs.tasks` (and OpenAnyPart) are this class with a different `task`; the task
only decides which (object, joint) instances are drawn. Users normally reach it through
`gym.make("AOT/<Name>-v0")`, which wraps it in the single-env numpy wrapper of `aot_envs.wrappers`.
"""

from __future__ import annotations

import importlib
import math
from typing import Any, Callable

import numpy as np
import sapien
import torch
import trimesh

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.geometry.trimesh_utils import get_component_meshes, get_render_shape_meshes, merge_meshes
from mani_skill.utils.structs import Articulation, Link, Pose

from aot_envs import EPISODE_STEPS
from aot_envs.assets.instance import Instance
from aot_envs.assets import joint_hold, loading
from aot_envs.camera import CameraSpec, add_depth_noise, camera_points_to_world, crop_and_resample, sample_camera_eye
from aot_envs.gripper import AOTFloatingPandaGripper
from aot_envs.observations import JOINT_TYPES, check_obs_mode
from aot_envs.tasks import OPEN_ANY_PART, get_task

SUCCESS_FRACTION = 0.8
"""Success: the target joint passes this fraction of its range (the paper's 80%)."""
CONTACT_WINDOW_STEPS = 5
"""An opening counts only if the gripper touched the moving part within this many control steps."""
NUM_PART_POINTS = 512
"""Points sampled on the moving part (link frame) for the reach reward."""
GRIPPER_START_DISTANCE = 0.4
"""The TCP starts this far (m) in front of the part's centre, plus `GRIPPER_START_JITTER`."""
GRIPPER_START_JITTER = 0.05
PARK_POSITION = (0.0, 0.0, -5.0)
"""Where the gripper waits, under the floor, while the goal clouds are rendered."""
CANONICAL_FRONT = np.array([-1.0, 0.0, 0.0])
"""PartNet-Mobility objects face -x once loaded (ManiSkill's cabinet tasks put the robot there)."""
SIDE_FACE_GAP = 0.35
"""A part whose centre is within this fraction of the half-extent of a side of the object's box faces
that side; otherwise (lids, handles on top) it faces `CANONICAL_FRONT`."""

# Where the AOT vector of each AOT mode comes from: "module:function" taking the env, returning (D,).
# `aot_envs` must not import `agents`, so the providers are looked up by name when first needed.
AOT_PROVIDERS: dict[str, str] = {
    "aot_gt": "agents.oracle:ground_truth_aot_vector",
    "aot": "agents.aotnet.perception:perceive",
}


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# The gripper's root joints (x, y, z, then rotations Rx Ry Rz) lock in gimbal when the TCP's approach
# is along the root x axis, and most parts are approached horizontally along world x (PartNet fronts
# face -x). The robot base is therefore turned so that its x axis points along world (0, 1, 1)/sqrt(2),
# a direction no grasp uses; `AOTEnv._step_action` turns world-frame actions into that base frame.
ROBOT_BASE_ROTATION = _rot_x(np.pi / 4) @ _rot_z(np.pi / 2)
"""World-from-base rotation of the flying gripper's root: (3, 3)."""


def _matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """(3, 3) rotation to a (w, x, y, z) quaternion."""
    w = np.sqrt(max(0.0, 1 + np.trace(rot))) / 2
    if w > 1e-6:
        return np.array([w, (rot[2, 1] - rot[1, 2]) / (4 * w), (rot[0, 2] - rot[2, 0]) / (4 * w), (rot[1, 0] - rot[0, 1]) / (4 * w)])
    i = int(np.argmax(np.diag(rot)))
    j, k = (i + 1) % 3, (i + 2) % 3
    v = np.zeros(4)
    v[i + 1] = np.sqrt(max(0.0, 1 + rot[i, i] - rot[j, j] - rot[k, k])) / 2
    v[0] = (rot[k, j] - rot[j, k]) / (4 * v[i + 1])
    v[j + 1] = (rot[j, i] + rot[i, j]) / (4 * v[i + 1])
    v[k + 1] = (rot[k, i] + rot[i, k]) / (4 * v[i + 1])
    return v


def _euler_xyz_from_matrix(rot: np.ndarray) -> np.ndarray:
    """(a, b, c) with rot = Rx(a) Ry(b) Rz(c), the order of the floating gripper's root joints."""
    b = np.arcsin(np.clip(rot[0, 2], -1.0, 1.0))
    a = np.arctan2(-rot[1, 2], rot[2, 2])
    c = np.arctan2(-rot[0, 1], rot[0, 0])
    return np.array([a, b, c])


def part_front(part_center: np.ndarray, bounds: tuple[np.ndarray, np.ndarray],
               body_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The horizontal direction a part faces: the side of the object's body it stands out of, else
    the side of the object's box it sits on, if any.

    part_center: (3,); bounds: the object's world bounding box (lo (3,), hi (3,)); body_bounds: that of
    its body (its static links; default: `bounds`). Returns a unit (3,) with z = 0.

    A part whose centre lies outside the body's box faces the side it lies beyond (the farthest, in
    fractions of the body's half-extent). That is asked of the body, not of the whole object: on a
    switch plate's thin front, three toggles make the object's box as deep as they are, so a side
    toggle's centre sits halfway into that depth and nearer a side face, and the side was taken for
    its front. Otherwise a part faces the side whose face its centre is within `SIDE_FACE_GAP` of the
    half-extent (a door in a cabinet's front), else `CANONICAL_FRONT` (lids, handles on top).
    """
    def gaps(lo: np.ndarray, hi: np.ndarray) -> dict[tuple[int, float], float]:
        """(axis, sign) -> distance of the centre inside that face, in fractions of the half-extent."""
        center, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-6)
        return {(axis, sign): float((half[axis] - sign * (part_center[axis] - center[axis])) / half[axis])
                for axis in (0, 1) for sign in (-1.0, 1.0)}

    def facing(axis: int, sign: float) -> np.ndarray:
        front = np.zeros(3)
        front[axis] = sign
        return front

    beyond = {face: gap for face, gap in gaps(*(body_bounds or bounds)).items() if gap < 0}
    if beyond:
        return facing(*min(beyond, key=beyond.get))
    best, best_gap = CANONICAL_FRONT, SIDE_FACE_GAP
    for face, gap in gaps(*bounds).items():
        if gap < best_gap - 1e-9 or (abs(gap - best_gap) < 1e-9 and best is not CANONICAL_FRONT):
            best, best_gap = facing(*face), gap
    return best


def _list_instances(task_name: str, asset_source: str, split: str, dataset_dir) -> list[Instance]:
    from aot_envs.assets.sources import list_instances

    task = None if task_name == OPEN_ANY_PART.name else task_name
    return list_instances(source=asset_source, split=split, dataset_dir=dataset_dir, task=task)


class AOTEnv(BaseEnv):
    """
    **Task Description:**
    A flying Franka Panda gripper (`floating_panda_gripper`, `pd_ee_delta_pose`) must open one
    movable part of an articulated object (a door, drawer, lid, handle, switch ...) from 0% of its
    joint range to at least 80%. The agent is told the goal by two point clouds of the object rendered
    at reset: the initial state (0%) and the final state (100%). The object stands on the ground at
    its category's real-world size; the other joints are held at 0%. Episodes last `EPISODE_STEPS`.

    **Randomizations:**
    - the (object, joint) instance is drawn from the task's split with the reset seed, unless
      `options={"object_id": ..., "joint": ...}` names one;
    - the goal camera's azimuth (±45° about the direction the part faces, `part_front`) and
      elevation (30-60°); it looks at the centre of the part's swept volume from a distance that
      fits it in view;
    - the depth noise of both clouds and their resampling to N points;
    - the gripper's start position (±`GRIPPER_START_JITTER` m per axis about a point
      `GRIPPER_START_DISTANCE` m in front of the part).

    **Success Conditions:**
    - the target joint is at or past 80% of its range, and
    - the gripper touched the moving part within the last `CONTACT_WINDOW_STEPS` control steps
      (a controlled opening: a part flung open without contact does not count).
    """

    SUPPORTED_ROBOTS = ["floating_panda_gripper"]
    SUPPORTED_OBS_MODES = ("none",)
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")

    def __init__(
        self,
        *args,
        task: str = OPEN_ANY_PART.name,
        obs_mode: str = "raw",
        asset_source: str = "procedural",
        dataset_dir: str | None = None,
        split: str = "test",
        num_points: int = 2048,
        camera: CameraSpec = CameraSpec(),
        instances: list[Instance] | None = None,
        aot_provider: str | Callable | None = None,
        robot_uids: str = "floating_panda_gripper",
        control_mode: str = "pd_ee_delta_pose",
        **kwargs,
    ):
        check_obs_mode(obs_mode)
        self.task_spec = get_task(task)
        self.aot_obs_mode = obs_mode
        self.num_points = int(num_points)
        if self.num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {num_points}")
        self.camera_spec = camera
        self._aot_provider = self._resolve_aot_provider(obs_mode, aot_provider)
        if instances is None:
            instances = _list_instances(self.task_spec.name, asset_source, split, dataset_dir)
        self.instances: list[Instance] = list(instances)
        if not self.instances:
            raise ValueError(
                f"no instances for task {self.task_spec.name} in source={asset_source!r} split={split!r}"
                f" dataset_dir={dataset_dir!r}; check the dataset path or generate the procedural set"
            )
        self.instance: Instance = self.instances[0]
        self._loaded_key: str | None = None
        super().__init__(
            *args, obs_mode="none", robot_uids=robot_uids, control_mode=control_mode,
            reconfiguration_freq=0, **kwargs,
        )

    # ------------------------------------------------------------------------------------------ #
    # Set-up
    # ------------------------------------------------------------------------------------------ #
    @staticmethod
    def _resolve_aot_provider(obs_mode: str, provider) -> Callable | None:
        if obs_mode not in AOT_PROVIDERS:
            return None
        if callable(provider):
            return provider
        target = provider or AOT_PROVIDERS[obs_mode]
        module, _, name = target.partition(":")
        try:
            return getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as e:
            if obs_mode == "aot":
                raise NotImplementedError(
                    "obs_mode='aot' is not implemented yet: AOTNet perception (issue 5). "
                    f"It needs {target} ({e}); use obs_mode='aot_gt' for the oracle's AOTs, "
                    "or pass aot_provider=<callable(env) -> vector>."
                ) from e
            raise ImportError(f"obs_mode={obs_mode!r} needs {target}: {e}") from e

    @property
    def _default_sensor_configs(self):
        s = self.camera_spec
        pose = sapien_utils.look_at(eye=[1.5, 0.0, 1.5], target=[0.0, 0.0, 0.5])
        return [CameraConfig("goal_camera", pose, s.width, s.height, fov=np.deg2rad(s.fov_deg),
                             near=s.near, far=s.far, shader_pack="minimal")]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=[2.0, -1.2, 1.6], target=[0.0, 0.0, 0.5])
        return CameraConfig("render_camera", pose, 512, 512, fov=1.0, near=0.01, far=100)

    def _load_agent(self, options: dict):
        # BaseEnv builds the agent named by `robot_uids`; a class there is built as is. The default
        # gripper gets the same robot with the lean CPU controller of `aot_envs.gripper`.
        uids = self.robot_uids
        if uids == AOTFloatingPandaGripper.uid:
            self.robot_uids = AOTFloatingPandaGripper
        try:
            super()._load_agent(options, sapien.Pose(q=_matrix_to_quat(ROBOT_BASE_ROTATION).tolist()))
        finally:
            self.robot_uids = uids
        rot = torch.as_tensor(ROBOT_BASE_ROTATION, dtype=torch.float32, device=self.device)
        self._world_to_base = torch.block_diag(rot, rot)
        """(6, 6): a row-vector (translation, rotation) action in world axes times this is in base axes."""

    def _step_action(self, action):
        """Actions arrive in world axes (translation and rotation); the controller wants base axes."""
        if action is not None and not isinstance(action, dict):
            a = torch.as_tensor(action, dtype=torch.float32, device=self.device)
            batched = a.ndim == 2
            a = a if batched else a[None]
            a = torch.cat([a[:, :6] @ self._world_to_base, a[:, 6:]], dim=1)
            action = a if batched else a[0]
        return super()._step_action(action)

    def _load_scene(self, options: dict):
        self.ground = build_ground(self.scene)
        loading.exclude_from_object_collisions(self.ground)
        sapien.set_log_level("off")  # PartNet meshes trigger many harmless convex-hull warnings
        self.loaded = loading.load_articulation(self.scene, self.instance)
        sapien.set_log_level("warn")
        self.object: Articulation = self.loaded.articulation
        self._loaded_key = self.instance.key

    def _after_reconfigure(self, options: dict):
        # The loader stands the object on the ground; keep that pose for every episode.
        self._object_pose = self.object.pose.raw_pose.clone()
        self._object_ids = np.array([link._objs[0].entity.per_scene_id for link in self.object.links])
        self.target_joint = self.loaded.joint
        self.target_link: Link = self.loaded.link
        self._target_index = self.loaded.joint_index
        self.joint_type = self.instance.joint_kind
        self._part_ids = np.array([self.target_link._objs[0].entity.per_scene_id])
        self._hold = joint_hold.for_object(self.loaded, gpu=self.gpu_sim_enabled)
        """Static friction that keeps a part gravity would open where it is left (None: not needed)."""
        self._part_points_local_np = self._sample_part_points(NUM_PART_POINTS)
        """(NUM_PART_POINTS, 3) points on the moving part, link frame (also as the tensor below)."""
        self._part_points_local = torch.as_tensor(self._part_points_local_np, dtype=torch.float32, device=self.device)
        lo, hi = self.loaded.bounds
        offset = self._object_pose[0, :3].cpu().numpy()
        self.object_bounds = (lo + offset, hi + offset)
        """World bounding box of the object at rest: (3,), (3,)."""
        body = self.links_mesh([link for link in self.object.links if link.name in self.loaded.static_links])
        self.body_bounds = self.object_bounds if body is None else tuple(np.asarray(body.bounds, np.float64))
        """World bounding box of the object's body (its static links), (3,), (3,): see `part_front`."""
        self._tcp_offset = None  # the TCP's offset from the root joints, measured at the first placement
        watched = (self.agent.finger1_link, self.agent.finger2_link, self.agent.robot.links_map["panda_hand"])
        self._contact_roles = {link._objs[0].entity: role for role, link in enumerate(watched)}
        """CPU contacts: entity -> 0 (left finger), 1 (right finger), 2 (hand); others are skipped."""

    def part_mesh(self, visual: bool = True) -> trimesh.Trimesh:
        """The moving part's mesh in its link frame (visual meshes by default, else collision)."""
        comp = self.target_link._objs[0]
        if visual:
            shapes = comp.entity.find_component_by_type(sapien.render.RenderBodyComponent).render_shapes
            meshes = [m for s in shapes for m in get_render_shape_meshes(s)]
        else:
            meshes = get_component_meshes(comp)
        mesh = merge_meshes(meshes)
        if mesh is None:
            raise ValueError(f"link {self.instance.link} of {self.instance.object_id} has no {'visual' if visual else 'collision'} mesh")
        return mesh

    def links_mesh(self, links: list[Link]) -> trimesh.Trimesh | None:
        """The visual meshes of some of the object's `links`, merged, world frame, current state (None
        if they have none)."""
        meshes = []
        for link in links:
            comp = link._objs[0].entity.find_component_by_type(sapien.render.RenderBodyComponent)
            mesh = None if comp is None else merge_meshes([m for shape in comp.render_shapes for m in get_render_shape_meshes(shape)])
            if mesh is not None:
                mesh.apply_transform(link.pose.to_transformation_matrix()[0].cpu().numpy())
                meshes.append(mesh)
        return merge_meshes(meshes) if meshes else None

    def _sample_part_points(self, n: int) -> np.ndarray:
        mesh = self.part_mesh(visual=False)
        pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
        return np.asarray(pts, np.float32)

    # ------------------------------------------------------------------------------------------ #
    # Episodes
    # ------------------------------------------------------------------------------------------ #
    LISTED_INSTANCES = 12
    """How many instance keys an unknown-instance error lists (a split holds hundreds)."""

    def _valid_instances(self, object_id: str) -> str:
        """The valid keys an unknown-instance error names: the object's own joints where the object is
        in the task, else the first `LISTED_INSTANCES` and how many there are."""
        valid = sorted({i.key for i in self.instances})
        own = sorted({i.key for i in self.instances if i.object_id == object_id})
        if own:
            return f"the object's joints in it: {', '.join(own)}"
        more = f", ... ({len(valid)} in all)" if len(valid) > self.LISTED_INSTANCES else ""
        return f"valid: {', '.join(valid[:self.LISTED_INSTANCES])}{more}"

    def choose_instance(self, seed: int | None, options: dict) -> Instance:
        """The instance of the next episode: named by options, else drawn with the seed."""
        object_id, joint = options.get("object_id"), options.get("joint")
        if object_id is not None:
            matches = [i for i in self.instances if i.object_id == str(object_id) and (joint is None or i.joint == joint)]
            if not matches:
                raise ValueError(f"no instance {object_id}:{joint} in task {self.task_spec.name}; "
                                 f"{self._valid_instances(str(object_id))}")
            return matches[0]
        if joint is not None:
            raise ValueError("options['joint'] needs options['object_id']")
        if seed is not None:  # a seeded reset restarts the draw, so unseeded resets after it replay too
            self._instance_rng = np.random.RandomState(seed)
        return self.instances[int(self._instance_rng.randint(len(self.instances)))]

    def reset(self, seed=None, options=None):
        """ManiSkill's reset with the instance chosen by `choose_instance`. The scene is rebuilt only
        when the instance changes, or with `options={"reconfigure": True}` (~0.3 s). Without a rebuild,
        PhysX keeps contact state across the reset's teleports: a same-seed episode then matches its
        first run only up to the first contact. Pass `reconfigure` where episodes must not depend on
        the ones before them (the evaluator does)."""
        options = dict(options or {})
        if not hasattr(self, "_instance_rng"):
            self._instance_rng = np.random.RandomState(0)
        if isinstance(seed, (list, tuple, np.ndarray)):
            seed = [int(s) for s in seed]
            inst = self.choose_instance(seed[0], options)
        else:
            inst = self.choose_instance(seed, options)
        # The loader freezes the non-target joints, so a new joint is a new articulation.
        if inst.key != self._loaded_key:
            options["reconfigure"] = True
        self.instance = inst
        return super().reset(seed=seed, options=options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        rng = self._batched_episode_rng[0]
        b = len(env_idx)
        self._episode_obs_cache = None  # rebuilt at the end, once the goal clouds and AOTs are known
        self.object.set_pose(Pose.create(self._object_pose.repeat(b, 1)))
        self.set_open_fraction(0.0)
        self._steps_since_contact = torch.full((self.num_envs,), 10**6, dtype=torch.int64, device=self.device)

        self._place_gripper(torch.tensor(PARK_POSITION), np.eye(3))
        self._render_goal_clouds(rng)
        self._place_gripper_at_start(rng)
        self._joint_spec = self.joint_spec_world()  # a fixed-root object's joint does not move
        self._finger_contact = torch.zeros((self.num_envs, 2), dtype=torch.bool, device=self.device)
        self._fingers_on_part = torch.zeros(self.num_envs, device=self.device)
        self._aot_vector = None
        if self._aot_provider is not None:
            self._aot_vector = np.asarray(self._aot_provider(self), np.float32)
        self._episode_obs_cache = self._episode_obs()

    def _part_center_world(self) -> np.ndarray:
        pts = self._part_points_world()[0]
        return ((pts.max(0).values + pts.min(0).values) / 2).cpu().numpy()

    def _part_points_world(self) -> torch.Tensor:
        """(B, NUM_PART_POINTS, 3) points on the moving part, world."""
        m = self._target_link_matrix()
        return self._part_points_local @ m[:, :3, :3].transpose(1, 2) + m[:, None, :3, 3]

    def _target_link_matrix(self) -> torch.Tensor:
        """(B, 4, 4) world pose of the moving link."""
        if self.gpu_sim_enabled:
            return self.target_link.pose.to_transformation_matrix()
        # One env on the CPU: SAPIEN's own matrix skips ManiSkill's batched quaternion ops.
        m = self.target_link._objs[0].entity_pose.to_transformation_matrix()
        return torch.as_tensor(m, dtype=torch.float32, device=self.device)[None]

    def _raw_pose(self, link) -> torch.Tensor:
        """(B, 7) world pose of a link: position and (w, x, y, z) quaternion, ManiSkill's `raw_pose`."""
        if self.gpu_sim_enabled:
            return link.pose.raw_pose
        # One env on the CPU: SAPIEN's pose directly, not through ManiSkill's batched `Pose`.
        pose = link._objs[0].entity_pose
        return torch.from_numpy(np.concatenate([pose.p, pose.q]).astype(np.float32))[None]

    def _tcp_to_part_distance(self) -> torch.Tensor:
        """(B,) distance from the TCP to the nearest of the part's sample points.

        The TCP is moved into the link frame, so that the points need not be moved.
        """
        if self.gpu_sim_enabled:
            m = self._target_link_matrix()
            tcp_local = ((self.agent.tcp.pose.p - m[:, :3, 3])[:, None] @ m[:, :3, :3])  # (B, 1, 3)
            return torch.linalg.norm(self._part_points_local - tcp_local, dim=-1).min(dim=1).values
        # One env on the CPU: a few numpy ops on SAPIEN's poses instead of a dozen small torch ops.
        m = self.target_link._objs[0].entity_pose.to_transformation_matrix()
        tcp_local = (self.agent.tcp._objs[0].entity_pose.p - m[:3, 3]) @ m[:3, :3]
        gap = self._part_points_local_np - tcp_local
        return torch.from_numpy(np.sqrt(np.einsum("ij,ij->i", gap, gap).min(keepdims=True)).astype(np.float32))

    @property
    def hold_effort(self) -> float:
        """The target joint's static hold (`aot_envs.assets.joint_hold`): the load it resists without
        slipping, N (prismatic) or N m (revolute); 0 where gravity does not open the part."""
        return 0.0 if self._hold is None else self._hold.effort

    def set_open_fraction(self, fraction: float):
        """Set the target joint to a fraction of its range (0 = closed, 1 = fully open); velocities zeroed."""
        loading.set_open_fraction(self.loaded, fraction)
        if self._hold is not None:
            self._hold.reset()

    def _render_goal_clouds(self, rng: np.random.RandomState):
        """Place the camera, render the object at 0% then at 100% of the target joint, restore 0%."""
        center0 = self._part_center_world()
        pts0 = self._part_points_world()[0]
        self.set_open_fraction(1.0)
        pts1 = self._part_points_world()[0]
        swept = torch.cat([pts0, pts1])
        center = ((swept.max(0).values + swept.min(0).values) / 2).cpu().numpy()
        radius = float(torch.linalg.norm(swept - torch.as_tensor(center, dtype=torch.float32), dim=1).max())
        self.front = part_front(center0, self.object_bounds, self.body_bounds)
        """Horizontal direction the target part faces (camera and gripper start on that side)."""
        eye = sample_camera_eye(center, radius, self.camera_spec, rng, front=self.front)
        sensor = self._sensors["goal_camera"]
        sensor.camera.set_local_pose(sapien_utils.look_at(eye=eye.tolist(), target=center.tolist()).sp)
        self.camera_eye = eye
        clouds, parts, valid = [], [], []
        self.raw_part_points: list[int] = []
        """Pixels of the target part in the initial and the final render (before cropping/resampling)."""
        for fraction in (0.0, 1.0):
            self.set_open_fraction(fraction)
            cloud, is_part, ok = self._capture_cloud(sensor, eye, rng)
            clouds.append(cloud)
            parts.append(is_part)
            valid.append(ok)
        self.set_open_fraction(0.0)
        self.cloud_initial, self.cloud_final = clouds
        self.cloud_part_mask = parts
        """Which resampled points lie on the moving part (privileged: for tests and the oracle only)."""
        self.cloud_valid = np.array(valid, np.float32)

    def _capture_cloud(self, sensor, eye: np.ndarray, rng: np.random.RandomState):
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        sensor.capture()
        images = sensor.get_obs(rgb=False, depth=False, position=True, segmentation=True)
        cam2world = sensor.get_params()["cam2world_gl"][0].cpu().numpy().astype(np.float64)
        position = images["position"][0].cpu().numpy().astype(np.float64) / 1000.0  # minimal shader: mm
        seg = images["segmentation"][0, ..., 0].cpu().numpy()
        world, hit = camera_points_to_world(np.concatenate([position, np.zeros_like(position[..., :1])], -1), cam2world)
        pts, ids = world[hit], seg[hit]
        pts = add_depth_noise(pts, eye, self.camera_spec, rng)
        self.raw_part_points.append(int(np.isin(ids, self._part_ids).sum()))
        return crop_and_resample(pts, ids, self._object_ids, self._part_ids, self.num_points, rng)

    # ------------------------------------------------------------------------------------------ #
    # The gripper
    # ------------------------------------------------------------------------------------------ #
    def _place_gripper(self, tcp_position: torch.Tensor, tcp_rotation: np.ndarray):
        """Put the TCP at a world pose through the six root joints (the base stays at `ROBOT_BASE_ROTATION`)."""
        robot = self.agent.robot
        base = ROBOT_BASE_ROTATION
        if self._tcp_offset is None:  # TCP pose at qpos = 0, in the base frame
            q = torch.zeros_like(robot.qpos)
            q[:, 6:] = 0.04
            robot.set_qpos(q)
            tcp = self.agent.tcp.pose
            self._tcp_offset = base.T @ tcp.p[0].cpu().numpy().astype(np.float64)
            self._tcp_rot0 = base.T @ tcp.to_transformation_matrix()[0, :3, :3].cpu().numpy().astype(np.float64)
        root_rot = base.T @ tcp_rotation @ self._tcp_rot0.T
        root_pos = base.T @ np.asarray(tcp_position, np.float64) - root_rot @ self._tcp_offset
        q = torch.zeros_like(robot.qpos)
        q[:, :3] = torch.as_tensor(root_pos, dtype=torch.float32)
        q[:, 3:6] = torch.as_tensor(_euler_xyz_from_matrix(root_rot), dtype=torch.float32)
        q[:, 6:] = 0.04
        robot.set_qpos(q)
        robot.set_qvel(torch.zeros_like(q))
        # The drives too: left at the last episode's targets, they made a reset's physics depend on
        # the episode before it (a same-seed rollout diverged after a first contact).
        robot.set_joint_drive_targets(q, joints=robot.active_joints)
        robot.set_joint_drive_velocity_targets(torch.zeros_like(q), joints=robot.active_joints)
        self.agent.controller.reset()

    def _place_gripper_at_start(self, rng: np.random.RandomState):
        front = self.front
        start = self._part_center_world() + GRIPPER_START_DISTANCE * front
        start = start + rng.uniform(-GRIPPER_START_JITTER, GRIPPER_START_JITTER, 3)
        # TCP z (approach) points at the object, fingers close horizontally.
        z = -front
        y = np.array([0.0, 1.0, 0.0])
        rot = np.stack([np.cross(y, z), y, z], axis=1)
        self._place_gripper(torch.as_tensor(start, dtype=torch.float32), rot)

    def _contacts(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(fingers touching anything (B, 2), fingers touching the part (B, 2), hand touching the part (B,)).

        A contact counts above 1e-3 N. Contacts between the gripper's own links do not: closed
        fingers press on each other, and a hook (closed fingers dragging an edge) that lost the part
        would still read as touching. On the CPU the contact list is read once per control step
        (ManiSkill's helpers read it once per query) and only contacts of the fingers or the hand
        (`_contact_roles`) are looked at; the GPU path uses ManiSkill's batched queries.
        """
        if self.gpu_sim_enabled:
            fingers = (self.agent.finger1_link, self.agent.finger2_link)
            hand = self.agent.robot.links_map["panda_hand"]
            pairwise = self.scene.get_pairwise_contact_forces
            force = lambda a, b: torch.linalg.norm(pairwise(a, b), dim=-1) > 1e-3
            net = self.agent.robot.get_net_contact_forces(["panda_leftfinger", "panda_rightfinger"])  # (B, 2, 3)
            between = pairwise(*fingers)  # (B, 3): on finger 1 from finger 2
            external = net - torch.stack([between, -between], dim=1)
            on_part = torch.stack([force(f, self.target_link) for f in fingers], dim=1)
            return torch.linalg.norm(external, dim=-1) > 1e-3, on_part, force(hand, self.target_link)
        roles, part_ent = self._contact_roles, self.target_link._objs[0].entity
        touch = [False] * 5  # finger 0 / 1 touching anything, finger 0 / 1 touching the part, hand on the part
        for contact in self.scene.px.get_contacts():
            a, b = contact.bodies[0].entity, contact.bodies[1].entity
            role_a, role_b = roles.get(a), roles.get(b)
            if (role_a is None) == (role_b is None):  # most: the object's own links, the ground; or the gripper's own
                continue
            if not self._impulse_exceeds(contact.points, 1e-3 * self.scene.timestep):
                continue
            for role, other in ((role_a, b), (role_b, a)):
                if role is None:
                    continue
                if role < 2:
                    touch[role] = True
                    touch[2 + role] = touch[2 + role] or other is part_ent
                else:
                    touch[4] = touch[4] or other is part_ent
        flags = torch.tensor([touch], device=self.device)  # (1, 5)
        return flags[:, 0:2], flags[:, 2:4], flags[:, 4]

    @staticmethod
    def _impulse_exceeds(points, threshold: float) -> bool:
        """Whether the contact's summed point impulse norms exceed `threshold` (stops once they do)."""
        total = 0.0
        for p in points:
            total += math.hypot(*p.impulse)
            if total > threshold:
                return True
        return False

    def _before_control_step(self):
        if self._hold is not None:
            self._hold.update()

    def _after_control_step(self):
        self._finger_contact, on_part, hand = self._contacts()
        touching = on_part.any(dim=1) | hand
        self._steps_since_contact = torch.where(touching, torch.zeros_like(self._steps_since_contact), self._steps_since_contact + 1)
        self._fingers_on_part = on_part.float().sum(dim=1)

    # ------------------------------------------------------------------------------------------ #
    # Evaluation, reward, observation
    # ------------------------------------------------------------------------------------------ #
    def open_fraction(self) -> torch.Tensor:
        """(B,) the target joint's position as a fraction of its range, clipped to [0, 1]."""
        return loading.open_fraction(self.loaded).clamp(0, 1)

    def evaluate(self) -> dict:
        fraction = self.open_fraction()
        opened = fraction >= SUCCESS_FRACTION
        controlled = self._steps_since_contact <= CONTACT_WINDOW_STEPS
        return dict(success=opened & controlled, opened=opened, controlled=controlled, open_fraction=fraction)

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        """Stages: reach the part (<= 1), grasp it (<= 1, half per finger), open it (<= 2); success = 4."""
        reach = 1 - torch.tanh(5 * self._tcp_to_part_distance())
        grasp = getattr(self, "_fingers_on_part", torch.zeros_like(reach)) / 2
        opening = (info["open_fraction"] / SUCCESS_FRACTION).clamp(0, 1)
        reward = reach + grasp + 2 * opening
        return torch.where(info["success"], torch.full_like(reward, 4.0), reward)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / 4.0

    def joint_spec_world(self) -> dict[str, np.ndarray]:
        """The target joint in the world frame: type one-hot (2,), axis (3,), pivot (3,), limits (2,)."""
        m = self.target_joint.get_global_pose().to_transformation_matrix()[0].cpu().numpy()
        limits = np.array([self.loaded.lower, self.loaded.upper], np.float32)
        one_hot = np.zeros(2, np.float32)
        one_hot[JOINT_TYPES.index(self.joint_type)] = 1
        return dict(joint_type=one_hot, joint_axis=m[:3, 0], joint_pivot=m[:3, 3], joint_limits=limits)

    def get_obs(self, info: dict | None = None, unflattened: bool = False) -> dict[str, torch.Tensor]:
        """Batched observation dict (B, ...), keys as documented in `aot_envs.observations`."""
        tcp = self.agent.tcp
        qpos = self.agent.robot.qpos
        if not hasattr(self, "_finger_contact"):  # before the first control step of the env
            self._finger_contact = self._contacts()[0]
        obs = dict(
            tcp_pose=self._raw_pose(tcp),
            tcp_velocity=torch.cat([tcp.linear_velocity, tcp.angular_velocity], dim=-1),
            gripper_opening=qpos[:, 6:8].sum(dim=-1, keepdim=True),
            finger_contact=self._finger_contact.float(),
        )
        if not hasattr(self, "cloud_initial"):  # during BaseEnv's construction-time reset
            return obs
        obs |= self._episode_obs_cache if self._episode_obs_cache is not None else self._episode_obs()
        if self.aot_obs_mode == "raw_jp":
            obs["part_pose"] = self._raw_pose(self.target_link)
        return obs

    def episode_obs_keys(self) -> tuple[str, ...]:
        """The observation keys fixed for an episode (see `_episode_obs`)."""
        return tuple(self._episode_obs_cache if self._episode_obs_cache is not None else self._episode_obs())

    def _episode_obs(self) -> dict[str, torch.Tensor]:
        """The entries fixed for an episode (goal clouds, joint spec, AOT vector), tiled to (B, ...).

        Built once at the end of `_initialize_episode`; a provider that reads the observation while
        the episode is being set up gets them built afresh, without the AOT vector it is computing.
        """
        b = self.num_envs
        tile = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32, device=self.device).expand(b, *np.shape(x))
        obs = dict(cloud_initial=tile(self.cloud_initial), cloud_final=tile(self.cloud_final), cloud_valid=tile(self.cloud_valid),
                    camera_eye=tile(self.camera_eye))
        if self.aot_obs_mode == "raw_jp":
            obs |= {k: tile(v) for k, v in self._joint_spec.items()}
        if self._aot_vector is not None:
            obs["aot"] = tile(self._aot_vector)
        return obs
