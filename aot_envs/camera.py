"""The goal camera: placement in the target part's front hemisphere, RGB-D capture, cropping, resampling.

The suite renders two point clouds at reset (the object at 0% and at 100% of the target joint) with
one RGB-D camera of known intrinsics. This module holds the pure geometry of that step, so that it can
be tested without a simulator:

- `sample_camera_eye`: a viewpoint in the front hemisphere of the target part, randomized in azimuth
  (±`CameraSpec.azimuth_deg` about the direction the part faces, `aot_envs.env.part_front`) and elevation
  (`CameraSpec.elevation_deg`, Where2Act's 30-60°), at a distance that fits the part's swept
  bounding sphere in the field of view.
- `camera_points_to_world`: SAPIEN's `Position` texture (OpenGL camera frame) to world points.
- `add_depth_noise`: the documented depth noise (see `CameraSpec.depth_noise_*`).
- `crop_and_resample`: keep the object's pixels (segmentation ids of its links; the gripper and the
  ground are dropped), then resample to a fixed N. An empty crop gives zeros and `valid=False`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraSpec:
    """Goal camera settings. At the defaults the target part covers >= 200 pixels of each render
    (tests/test_env_episode.py); after uniform resampling to N its share of the cloud is its share of
    the object's visible surface."""

    width: int = 320
    """Image width in pixels."""
    height: int = 320
    """Image height in pixels."""
    fov_deg: float = 50.0
    """Vertical field of view, degrees (intrinsics: fy = (height/2) / tan(fov/2), principal point at the centre)."""
    azimuth_deg: float = 45.0
    """Azimuth is drawn uniformly in ±this, about the direction the part faces."""
    elevation_deg: tuple[float, float] = (30.0, 60.0)
    """Elevation range above the horizontal, degrees (Where2Act's)."""
    fit_margin: float = 1.25
    """The part's swept bounding sphere, times this, fills the field of view."""
    min_distance: float = 0.15
    """The camera is never closer than this to the part centre, metres."""
    depth_noise_base: float = 0.001
    """Depth noise: Gaussian along each pixel's ray with std `base + slope * depth` metres."""
    depth_noise_slope: float = 0.002
    """See `depth_noise_base` (0.2% of the depth)."""
    near: float = 0.01
    far: float = 20.0

    def intrinsic(self) -> np.ndarray:
        """The pinhole intrinsic matrix K: (3, 3)."""
        fy = (self.height / 2) / np.tan(np.deg2rad(self.fov_deg) / 2)
        return np.array([[fy, 0, self.width / 2], [0, fy, self.height / 2], [0, 0, 1]], dtype=np.float64)


def sample_camera_eye(
    center: np.ndarray, radius: float, spec: CameraSpec, rng: np.random.RandomState,
    front: np.ndarray = np.array([-1.0, 0.0, 0.0]),
) -> np.ndarray:
    """A camera position in the front hemisphere of a part.

    center: (3,) the point looked at (part centre, world); radius: the part's swept bounding sphere, m;
    front: (3,) horizontal direction the part faces. Returns eye: (3,).
    """
    az0 = np.arctan2(front[1], front[0])
    az = az0 + np.deg2rad(rng.uniform(-spec.azimuth_deg, spec.azimuth_deg))
    el = np.deg2rad(rng.uniform(*spec.elevation_deg))
    # Horizontal FOV equals vertical for square images; fit the sphere in the smaller one.
    half = np.deg2rad(spec.fov_deg) / 2
    dist = max(spec.min_distance, spec.fit_margin * radius / np.sin(half))
    direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return np.asarray(center, dtype=np.float64) + dist * direction


def camera_points_to_world(position: np.ndarray, cam2world_gl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SAPIEN's `Position` texture to world points.

    position: (H, W, 4) float, xyz in the OpenGL camera frame (camera looks along -z), w = 0 on hits;
    cam2world_gl: (4, 4). Returns (points (H, W, 3) world, hit (H, W) bool: a surface within `far`).
    """
    xyz = position[..., :3].astype(np.float64)
    hit = xyz[..., 2] < 0  # background pixels have z == 0
    world = xyz @ cam2world_gl[:3, :3].T + cam2world_gl[:3, 3]
    return world, hit


def add_depth_noise(points: np.ndarray, eye: np.ndarray, spec: CameraSpec, rng: np.random.RandomState) -> np.ndarray:
    """Perturb points along their viewing rays by Gaussian depth noise.

    points: (M, 3) world; eye: (3,) camera centre. Std = `depth_noise_base + depth_noise_slope * depth`.
    Returns (M, 3).
    """
    if len(points) == 0:
        return points
    ray = points - eye
    depth = np.linalg.norm(ray, axis=1, keepdims=True)
    std = spec.depth_noise_base + spec.depth_noise_slope * depth
    noise = rng.standard_normal((len(points), 1)) * std
    return points + ray / np.maximum(depth, 1e-9) * noise


def crop_and_resample(
    points: np.ndarray, seg_ids: np.ndarray, keep_ids: np.ndarray, part_ids: np.ndarray,
    num_points: int, rng: np.random.RandomState,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Keep the pixels of the object's links and resample them to a fixed count.

    points: (M, 3) world points of hit pixels; seg_ids: (M,) per-pixel link ids; keep_ids: ids of the
    object's links; part_ids: ids of the target link. Returns (cloud (N, 3) float32, is_part (N,) bool,
    valid). Fewer than N points are resampled with replacement; none gives zeros and valid=False.
    """
    keep = np.isin(seg_ids, keep_ids)
    pts, ids = points[keep], seg_ids[keep]
    if len(pts) == 0 or not np.isfinite(pts).all():
        return np.zeros((num_points, 3), np.float32), np.zeros(num_points, bool), False
    idx = rng.choice(len(pts), num_points, replace=len(pts) < num_points)
    return pts[idx].astype(np.float32), np.isin(ids[idx], part_ids), True
