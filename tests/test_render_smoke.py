"""SAPIEN really renders on this machine's CPU (Mesa lavapipe >= 24.3).

This never skips: a broken Vulkan set-up must fail here loudly, with the fix named, instead of
surfacing later as empty point clouds.
"""

import numpy as np


def test_sapien_camera_sees_a_box():
    import sapien

    scene = sapien.Scene()
    scene.set_ambient_light([0.5, 0.5, 0.5])
    builder = scene.create_actor_builder()
    builder.add_box_visual(half_size=[0.1, 0.1, 0.1])
    builder.build_static(name="box")
    # ManiSkill switches the global camera shader (its "minimal" one has no Position picture), so
    # this camera asks for SAPIEN's default shader and puts the setting back.
    shader = sapien.render.get_camera_shader_dir()
    sapien.render.set_camera_shader_dir("default")
    try:
        camera = scene.add_camera("smoke", 64, 64, 1.0, 0.01, 10.0)
    except RuntimeError as e:  # pragma: no cover - only on a broken set-up
        raise AssertionError(
            f"SAPIEN found no Vulkan rendering device ({e}). Run `make setup`, which installs "
            "Mesa >= 24.3 (libvulkan1, mesa-vulkan-drivers) from bookworm-backports."
        ) from e
    finally:
        sapien.render.set_camera_shader_dir(shader)
    camera.set_local_pose(sapien.Pose([-0.6, 0.0, 0.0]))  # looks along +x at the box
    scene.update_render()
    camera.take_picture()
    position = camera.get_picture("Position")  # (H, W, 4): xyz in camera frame, w = depth buffer
    assert position.shape == (64, 64, 4)
    hit = position[..., 3] < 1.0
    # The 0.2 m box at 0.5 m covers the image centre and not the corners.
    assert hit[32, 32] and not hit[0, 0]
    depth = -position[..., 2][hit]  # SAPIEN cameras look along -z of the OpenGL frame
    assert np.all(np.isfinite(depth))
    assert np.allclose(depth.min(), 0.5, atol=0.02), depth.min()
    assert 100 < hit.sum() < 64 * 64
