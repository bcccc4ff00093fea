"""Camera placement, cloud cropping/resampling, observation spaces and the AOT vector: no simulator."""

import numpy as np
import pytest

from aot_envs.camera import CameraSpec, add_depth_noise, camera_points_to_world, crop_and_resample, sample_camera_eye
from aot_envs.observations import (AOTVectorLayout, OBS_MODES, clip_to_space, decode_aot, encode_aot,
                                   observation_space)


def test_camera_eye_is_in_the_front_hemisphere_within_the_elevation_band():
    spec = CameraSpec()
    rng = np.random.RandomState(0)
    center = np.array([0.2, -0.1, 0.5])
    front = np.array([-1.0, 0.0, 0.0])
    for _ in range(200):
        eye = sample_camera_eye(center, 0.3, spec, rng, front=front)
        d = eye - center
        el = np.degrees(np.arcsin(d[2] / np.linalg.norm(d)))
        az = np.degrees(np.arctan2(d[1], d[0]) - np.arctan2(front[1], front[0]))
        az = (az + 180) % 360 - 180
        assert spec.elevation_deg[0] - 1e-6 <= el <= spec.elevation_deg[1] + 1e-6
        assert abs(az) <= spec.azimuth_deg + 1e-6
        # The part's bounding sphere fits in the field of view.
        assert 0.3 / np.linalg.norm(d) <= np.sin(np.radians(spec.fov_deg / 2)) + 1e-9


def test_camera_points_to_world_inverts_the_camera_pose():
    rng = np.random.RandomState(1)
    cam2world = np.eye(4)
    cam2world[:3, 3] = [1.0, 2.0, 3.0]
    cam2world[:3, :3] = np.linalg.qr(rng.randn(3, 3))[0]
    local = np.zeros((2, 3, 4))
    local[..., 2] = -1.0  # 1 m in front of an OpenGL camera
    local[0, 0, :3] = 0  # background pixel
    world, hit = camera_points_to_world(local, cam2world)
    assert not hit[0, 0] and hit[1:].all()
    np.testing.assert_allclose(world[1, 1], cam2world[:3, :3] @ [0, 0, -1] + cam2world[:3, 3])


def test_depth_noise_has_the_documented_std_along_the_ray():
    spec = CameraSpec()
    rng = np.random.RandomState(2)
    eye = np.zeros(3)
    pts = np.tile([[0.0, 0.0, 2.0]], (20000, 1))
    noisy = add_depth_noise(pts, eye, spec, rng)
    np.testing.assert_allclose(noisy[:, :2], 0, atol=1e-12)  # only along the ray
    expected = spec.depth_noise_base + spec.depth_noise_slope * 2.0
    assert abs(noisy[:, 2].std() - expected) < 0.05 * expected


def test_crop_keeps_only_object_ids_and_resamples_to_n():
    rng = np.random.RandomState(3)
    pts = rng.randn(500, 3)
    ids = np.repeat([1, 2, 3], [100, 150, 250])  # 1 = gripper, 2 = object body, 3 = moving part
    cloud, is_part, valid = crop_and_resample(pts, ids, np.array([2, 3]), np.array([3]), 64, rng)
    assert valid and cloud.shape == (64, 3) and cloud.dtype == np.float32
    kept = {tuple(p) for p in pts[ids > 1].astype(np.float32)}
    assert all(tuple(p) in kept for p in cloud)
    part = {tuple(p) for p in pts[ids == 3].astype(np.float32)}
    assert all((tuple(p) in part) == m for p, m in zip(cloud, is_part))
    big, _, _ = crop_and_resample(pts, ids, np.array([2, 3]), np.array([3]), 1000, rng)
    assert big.shape == (1000, 3)  # fewer points than N: resampled with replacement


@pytest.mark.parametrize("points", [np.zeros((0, 3)), np.full((5, 3), np.nan)])
def test_empty_or_degenerate_crop_is_flagged_never_nan(points):
    cloud, is_part, valid = crop_and_resample(points, np.full(len(points), 2), np.array([2]), np.array([2]), 32,
                                              np.random.RandomState(0))
    assert not valid and np.isfinite(cloud).all() and (cloud == 0).all() and not is_part.any()


@pytest.mark.parametrize("mode", [m for m in OBS_MODES])
def test_observation_spaces_are_finite_and_clipping_lands_inside(mode):
    space = observation_space(mode, 128, aot_dim=20)
    for sub in space.spaces.values():
        assert np.isfinite(sub.low).all() and np.isfinite(sub.high).all() and sub.dtype == np.float32
    wild = {k: np.full(sub.shape, 1e9, np.float32) for k, sub in space.spaces.items()}
    wild["tcp_pose"][0] = np.nan
    clipped = clip_to_space(wild, space)
    assert space.contains(clipped)
    assert clipped["tcp_pose"][0] == 0


def test_aot_vector_round_trips():
    layout = AOTVectorLayout(("cuboid", "cylinder", "bar_handle"), max_params=4)
    pose = np.eye(4)
    pose[:3, :3] = np.linalg.qr(np.random.RandomState(4).randn(3, 3))[0]
    if np.linalg.det(pose[:3, :3]) < 0:
        pose[:3, 2] *= -1
    pose[:3, 3] = [0.1, -0.2, 0.3]
    vec = encode_aot(layout, "cylinder", [0.02, 0.1], pose, "prismatic", [1, 0, 0], [0, 0, 0.4], [0, 0.3])
    assert vec.shape == (layout.dim,) and vec[:3].tolist() == [0, 1, 0]
    out = decode_aot(layout, vec)
    assert out["template"] == "cylinder" and out["joint_type"] == "prismatic"
    np.testing.assert_allclose(out["params"], [0.02, 0.1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(out["pose"], pose, atol=1e-5)
    np.testing.assert_allclose(out["limits"], [0, 0.3], atol=1e-6)
    with pytest.raises(ValueError, match="unknown geometric template"):
        encode_aot(layout, "torus", [1], pose, "revolute", [1, 0, 0], [0, 0, 0], [0, 1])
