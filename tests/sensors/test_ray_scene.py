"""The depth camera's culled ray scene: the same image as the whole model's, from fewer geoms."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.robots.go2_model import go2_spec
from parkour_torchrl.sensors import DepthCamera, DepthCameraConfig
from parkour_torchrl.sensors.ray_scene import FrustumBoxScene
from parkour_torchrl.sim.backends import make_backend

FIXED = DepthCameraConfig(randomize=False)
BASE = np.array([0.0, 0.0, 0.42])


def _camera_frame() -> tuple[np.ndarray, np.ndarray]:
    """The FIXED camera's centre and camera-to-world rotation over a level, unyawed base at BASE."""
    pitch = math.radians(sum(FIXED.pitch_deg) / 2)
    c, s = math.cos(pitch), math.sin(pitch)
    return BASE + np.array(FIXED.pos_mean), np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _pair(**kwargs):
    """(culled camera, whole-model camera) on one sim, with the same poses."""
    sim = kwargs.pop("sim")
    config = kwargs.pop("config", FIXED)
    culled = DepthCamera(sim, config, generator=torch.Generator().manual_seed(0))
    whole = DepthCamera(sim, config, generator=torch.Generator().manual_seed(0), cull=False)
    return culled, whole


def test_boxes_out_of_the_frustum_or_range_are_culled_and_the_image_is_unchanged():
    origin, camera = _camera_frame()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, camera.reshape(-1))
    tan_half = math.tan(math.radians(sum(FIXED.horizontal_fov_deg) / 4))  # the mean FOV, halved
    spec = go2_spec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0])
    # cubes of half side 0.05 (0.25 for the depth cases) aligned with the camera, centred at
    # camera-frame points (forward, left, up): which the culling must keep, and which drop
    cases = {
        "ahead": ((1.5, 0.0, 0.0), 0.25, True),
        "behind": ((-1.0, 0.0, 0.0), 0.25, False),
        "beyond_far": ((3.3, 0.0, 0.0), 0.25, False),  # nearest face at depth 3.05 > far = 3
        "across_far": ((3.0, 0.0, 0.0), 0.25, True),  # its front at 2.75 is in the image
        "past_the_left_edge": ((1.0, tan_half * 1.05 + 0.051, 0.0), 0.05, False),
        "on_the_right_edge": ((1.0, -(tan_half - 0.01), 0.0), 0.05, True),  # the last column's rays hit it
    }
    for name, (local, half, _) in cases.items():
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[half] * 3,
                                pos=(origin + camera @ np.array(local)).tolist(), quat=quat.tolist())
    # a static body's frame composes with its geom's; a geom in its body's frame (sameframe)
    tilted = spec.worldbody.add_body(pos=[1.6, 0.6, 0.0], quat=[math.cos(0.3), 0.0, math.sin(0.3), 0.0])
    tilted.add_geom(name="tilted", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.3, 0.2, 0.05], pos=[0.1, 0.0, 0.2])
    tilted.add_geom(name="body_frame", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.1])
    model = spec.compile()
    sim = make_backend("mujoco_batch", model, 2, num_threads=1)
    sim.qpos[:, 0:3] = torch.tensor(BASE)
    sim.qpos[:, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    culled, whole = _pair(sim=sim)
    image = culled.render()
    scene = culled.ray_scene
    assert scene is not None and len(scene.planes) == 1
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in scene.boxes]
    assert set(names) == set(cases) | {"tilted", "body_frame"}  # the robot's boxes are not in it
    origins, rotation = culled.pose()
    half_width = culled._scale * (FIXED.width / 2)
    kept = scene.visible(origins, rotation, half_width, half_width * FIXED.height / FIXED.width, FIXED.far)
    for name, (_, _, expected) in cases.items():
        assert bool(kept[0, names.index(name)]) is expected, name
    torch.testing.assert_close(image, whole.render(), atol=1e-5, rtol=0)
    # the kept edge box and the tilted ones are in the image (not a scene that is far everywhere)
    assert image[0, 0, :, -1].lt(1.2).any() and image.lt(FIXED.far).float().mean() > 0.3
    pos, _ = scene.world_poses(scene.boxes)
    np.testing.assert_allclose(pos[0].numpy(), _kinematics(model).geom_xpos[scene.boxes.numpy()], atol=1e-12)


def _kinematics(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return data


def test_the_culled_image_is_the_whole_scenes_on_the_grid_through_steps_and_resets():
    # every tile type (the pads are tilted boxes), random actions, 0.4 s episodes: resets to new tiles
    env = ParkourEnv(6, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0, episode_length_s=0.4)
    culled, whole = _pair(sim=env.sim, config=DepthCameraConfig())
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for step in range(30):
        td["action"] = torch.rand(6, 12, generator=gen) * 1.2 - 0.6
        td = env.step(td)["next"]
        if step % 10 == 9:
            torch.testing.assert_close(culled.render(), whole.render(), atol=1e-5, rtol=0)
    some = torch.tensor([1, 4])
    torch.testing.assert_close(culled.render(some), whole.render(some), atol=1e-5, rtol=0)
    scene = culled.ray_scene
    # the pool's 35 boxes per sim; each camera casts against a handful of them
    assert len(scene.boxes) == env.mj_model.ngeom - 14 and scene.slots < len(scene.boxes)
    origins, rotation = culled.pose()
    half_width = culled._scale * (culled.config.width / 2)
    kept = scene.visible(origins, rotation, half_width, half_width * 0.75, culled.config.far)
    assert 0 < int(kept.sum(dim=1).max()) < len(scene.boxes) // 2


def test_the_scene_grows_its_slots_when_a_camera_sees_more_boxes():
    env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0)
    scene = FrustumBoxScene(env.sim, exclude_tree=1, slots=1)
    visible = torch.zeros(2, len(scene.boxes), dtype=torch.bool)
    visible[1, :3] = True
    scene.update(visible)
    assert scene.slots >= 3
    group = scene._slot_fields["geom_group"]
    assert group[1, 1:].eq(0).sum() == 3 and group[0, 1:].eq(0).sum() == 0  # shown / parked slots


def test_scenes_it_cannot_cull_are_cast_whole_and_bad_input_is_refused():
    env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2, "roughness": (0.02, 0.04)}, num_threads=1, seed=0)
    culled, whole = _pair(sim=env.sim, config=DepthCameraConfig(height=12, width=16))
    assert torch.equal(culled.render(), whole.render()) and culled.ray_scene is None  # a height field
    with pytest.raises(ValueError, match="^cull must be a bool, got 'yes'$"):
        DepthCamera(env.sim, cull="yes")
    with pytest.raises(ValueError, match="^FrustumBoxScene cannot stand in for this scene: geom 'terrain_0' is a height field"):
        FrustumBoxScene(env.sim, exclude_tree=1)
