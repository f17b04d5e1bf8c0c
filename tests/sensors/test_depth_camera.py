"""The head depth camera on mujoco_batch: geometry against analytic scenes, randomisation, no effect on physics."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import build_go2_model, go2_spec
from parkour_torchrl.sensors import DepthCamera, DepthCameraConfig
from parkour_torchrl.sensors.depth_camera import pinhole_directions
from parkour_torchrl.sim.backends import make_backend
from parkour_torchrl.sim.ops import quat_to_matrix

BASE_HEIGHT = 0.42
FIXED = DepthCameraConfig(randomize=False)
SMALL_GRID = {"num_rows": 2, "num_cols": 6}


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _place_base(sim, xyz, yaw: float = 0.0) -> None:
    sim.qpos[:, 0:3] = torch.tensor(xyz, dtype=sim.dtype)
    sim.qpos[:, 3:7] = torch.tensor([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], dtype=sim.dtype)


def _centre_pixels(depth: torch.Tensor) -> torch.Tensor:
    h, w = depth.shape[-2:]
    return depth[..., h // 2 - 1 : h // 2 + 1, w // 2 - 1 : w // 2 + 1]


def test_a_box_facing_the_camera_reads_its_distance_at_the_centre_pixel():
    """A box face normal to the optical axis, 1.5 m ahead of the camera (base yawed 30 deg, camera pitched down)."""
    yaw, distance, half = math.radians(30.0), 1.5, 0.2
    pitch = math.radians(sum(FIXED.pitch_deg) / 2)
    base = np.array([1.0, -0.5, BASE_HEIGHT + 0.3])
    # the camera's centre and axis, built here independently of the camera's own maths
    origin = base + _rot_z(yaw) @ np.array(FIXED.pos_mean)
    axis = _rot_z(yaw) @ _rot_y(pitch) @ np.array([1.0, 0.0, 0.0])
    spec = go2_spec()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (_rot_z(yaw) @ _rot_y(pitch)).reshape(-1))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, 1.0, 1.0],
                            pos=(origin + axis * (distance + half)).tolist(), quat=quat.tolist())
    sim = make_backend("mujoco_batch", spec.compile(), 1, num_threads=1)
    _place_base(sim, base, yaw)
    depth = DepthCamera(sim, FIXED, generator=torch.Generator().manual_seed(0)).render()
    assert depth.shape == (1, 1, 120, 160) and depth.dtype == torch.float32
    # the face is normal to the axis: every pixel on it has z-depth `distance`
    torch.testing.assert_close(_centre_pixels(depth), torch.full((1, 1, 2, 2), distance), atol=0.01, rtol=0)
    assert abs(float(_centre_pixels(depth).mean()) - distance) < 1e-5


def _analytic_ground_depth(base_z: float, pos, pitch: float, fov: float, height: int, width: int, far: float):
    """z-depth of the plane z = 0 per pixel for a level base, from the pixel angles (numpy, float64)."""
    focal = (width / 2) / math.tan(fov / 2)
    j = np.arange(width) + 0.5 - width / 2
    i = np.arange(height) + 0.5 - height / 2
    rays = np.stack(np.broadcast_arrays(focal, -j[None, :], -i[:, None]), -1) / focal  # camera frame, x forward
    world = rays @ _rot_y(pitch).T
    z0 = base_z + pos[2]
    t = np.where(world[..., 2] < 0, z0 / np.maximum(-world[..., 2], 1e-300), np.inf)  # along the axis-1 ray
    return np.where(t > far, far, t)  # axis component 1: t is the z-depth


def test_ground_pixels_match_the_distance_to_the_plane():
    sim = make_backend("mujoco_batch", build_go2_model(), 1, num_threads=1)
    _place_base(sim, [0.3, 0.2, BASE_HEIGHT])
    camera = DepthCamera(sim, FIXED, generator=torch.Generator().manual_seed(0))
    pitch, fov = float(camera.angles[0, 1]), float(camera.horizontal_fov[0])
    depth = camera.render()[0, 0].double().numpy()
    expected = _analytic_ground_depth(BASE_HEIGHT, FIXED.pos_mean, pitch, fov, 120, 160, FIXED.far)
    ground = expected < FIXED.far
    assert 0.3 < ground.mean() < 0.9  # the view holds both ground and "nothing" (beyond far)
    np.testing.assert_allclose(depth[ground], expected[ground], atol=1e-5, rtol=1e-6)  # float32 image
    assert (depth[~ground] == FIXED.far).all()
    # rows below are nearer: the camera looks down at a plane
    assert (np.diff(depth[ground.all(axis=1)][:, 80]) < 0).all()


def _ground_scene(num_envs: int):
    sim = make_backend("mujoco_batch", build_go2_model(), num_envs, num_threads=1)
    _place_base(sim, [0.0, 0.0, BASE_HEIGHT])
    return sim, DepthCamera(sim, FIXED, generator=torch.Generator().manual_seed(0))


def test_the_mount_pose_moves_the_image_as_it_should():
    sim, camera = _ground_scene(5)
    deg = math.radians
    base = dict(position=torch.tensor(FIXED.pos_mean), angles=torch.tensor([0.0, deg(22.9), 0.0]),
                horizontal_fov=torch.tensor(deg(87.0)))
    camera.set_pose(torch.arange(5), **base)
    camera.set_pose([1], angles=torch.tensor([0.0, deg(30.0), 0.0]))  # pitched further down
    camera.set_pose([2], position=torch.tensor([0.32, -0.0175, 0.25]))  # mounted higher
    camera.set_pose([3], angles=torch.tensor([deg(10.0), deg(22.9), 0.0]))  # rolled: left side up
    camera.set_pose([4], horizontal_fov=torch.tensor(deg(60.0)))  # narrower
    depth = camera.render()[:, 0]
    ground = depth < FIXED.far
    centre = depth[:, 60:62, 79:81].mean(dim=(1, 2))
    assert centre[1] < centre[0] and ground[1].sum() > ground[0].sum()  # pitch down: the ground comes closer
    assert centre[2] > centre[0]  # higher: the same ray reaches the ground further away
    left, right = ground[3, :, :80].sum(), ground[3, :, 80:].sum()
    assert left < right  # rolled left side up: less ground on the left
    assert torch.equal(ground[0, :, :80].sum(), ground[0, :, 80:].sum())  # level: symmetric
    assert depth[4, -1, 80] > depth[0, -1, 80]  # narrower: the bottom row looks less steeply down


def test_per_episode_poses_follow_the_config_and_reset_only_the_given_envs():
    sim = make_backend("mujoco_batch", build_go2_model(), 2000, num_threads=1)
    config = DepthCameraConfig(height=4, width=4)
    camera = DepthCamera(sim, config, generator=torch.Generator().manual_seed(3))
    deg = torch.rad2deg(camera.angles)
    fov = torch.rad2deg(camera.horizontal_fov)
    for k, name in enumerate(("roll_deg", "pitch_deg", "yaw_deg")):
        low, high = getattr(config, name)
        assert deg[:, k].min() >= low and deg[:, k].max() <= high and deg[:, k].std() > (high - low) / 4
    assert fov.min() >= 85 and fov.max() <= 89
    torch.testing.assert_close(camera.position.mean(0), torch.tensor(config.pos_mean, dtype=torch.float64), atol=2e-3, rtol=0)
    torch.testing.assert_close(camera.position.std(0), torch.tensor(config.pos_std, dtype=torch.float64), atol=2e-3, rtol=0.1)
    # the same seed draws the same poses; a reset redraws only the envs named
    again = DepthCamera(sim, config, generator=torch.Generator().manual_seed(3))
    assert torch.equal(again.angles, camera.angles) and torch.equal(again.position, camera.position)
    before = camera.angles.clone()
    camera.reset(torch.tensor([5, 7]))
    changed = (camera.angles != before).any(dim=1)
    assert changed.nonzero().flatten().tolist() == [5, 7]


def test_the_robot_is_invisible_to_its_camera_even_from_inside_the_base():
    sim, camera = _ground_scene(1)
    camera.set_pose([0], position=torch.zeros(3), angles=torch.tensor([0.0, math.pi / 2, 0.0]))  # straight down
    depth = camera.render()
    # from the base's centre the first hit is the ground, 0.42 m below, not the base box
    torch.testing.assert_close(_centre_pixels(depth), torch.full((1, 1, 2, 2), BASE_HEIGHT), atol=1e-5, rtol=0)
    origins, directions = camera.world_rays()
    assert (sim.cast_rays(origins, directions) < 0.1).all()  # without the exclusion the base box is hit
    # only the ray group moved: collisions do not read it
    assert sim.env_model(0).geom_group[0] == 0  # the ground plane stays in group 0


def test_cast_rays_of_some_envs_and_misses():
    sim = make_backend("mujoco_batch", build_go2_model(), 3, num_threads=1)
    _place_base(sim, [0.0, 0.0, BASE_HEIGHT])
    sim.qpos[1, 2] = 1.0
    origins = sim.qpos[:, None, :3] + torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64)
    directions = torch.tensor([[[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]], dtype=torch.float64).expand(3, 2, 3)
    dist = sim.cast_rays(origins[1:], directions[1:], env_ids=torch.tensor([1, 2]))
    assert dist.shape == (2, 2) and dist.dtype == torch.float64
    torch.testing.assert_close(dist[:, 0], torch.tensor([1.0, BASE_HEIGHT], dtype=torch.float64))
    assert (dist[:, 1] == -1).all()  # up: nothing there
    # rays are parametric, as mj_ray's: a direction twice as long meets the ground at half the t
    half = sim.cast_rays(origins, 2 * directions)
    torch.testing.assert_close(half[:, 0], torch.tensor([BASE_HEIGHT, 1.0, BASE_HEIGHT], dtype=torch.float64) / 2)


def test_world_rays_are_the_pinhole_rays_rotated_by_body_and_mount():
    sim = make_backend("mujoco_batch", build_go2_model(), 3, num_threads=1)
    _place_base(sim, [1.0, 2.0, BASE_HEIGHT], yaw=0.7)
    sim.qpos[1, 3:7] = torch.tensor([0.9, 0.1, -0.2, 0.3], dtype=torch.float64) / math.sqrt(0.95)  # tilted too
    camera = DepthCamera(sim, DepthCameraConfig(height=6, width=8), generator=torch.Generator().manual_seed(2))
    origins, directions = camera.world_rays()
    body = quat_to_matrix(sim.qpos[:, 3:7])
    expected = torch.bmm(pinhole_directions(camera.horizontal_fov, 6, 8), (body @ camera._mount).transpose(1, 2))
    torch.testing.assert_close(directions, expected)
    torch.testing.assert_close(origins[:, 0], sim.qpos[:, :3] + (body @ camera.position[:, :, None])[..., 0])


def test_rendering_between_steps_leaves_the_physics_bitwise_unchanged():
    """Batch.ray reruns kinematics in each simulation; the trajectory must not notice."""

    def rollout(render: bool) -> tuple[torch.Tensor, int]:
        env = ParkourEnv(4, terrain=SMALL_GRID, num_threads=1, seed=0)
        camera = DepthCamera(env.sim, DepthCameraConfig(height=30, width=40), generator=torch.Generator().manual_seed(0))
        generator = torch.Generator().manual_seed(1)
        td = env.reset()
        states, images, done = [], [], 0
        for _ in range(60):  # falls and resets included
            td["action"] = 2.0 * (2 * torch.rand(4, go2.NUM_JOINTS, generator=generator) - 1)
            out, td = env.step_and_maybe_reset(td)
            done += int(out["next", "done"].sum())
            if render:  # at every step: each one follows a ray cast
                images.append(camera.render())
            states.append(torch.cat([env.sim.qpos, env.sim.qvel, env.sim.sensordata], dim=1).clone())
        if render:
            assert (torch.stack(images) < camera.config.far).any()
        assert env.num_diverged == 0
        return torch.stack(states), done

    with_camera, resets = rollout(render=True)
    without, _ = rollout(render=False)
    assert resets > 0
    assert torch.equal(with_camera, without)


@pytest.mark.parametrize("bad, message", [
    (dict(height=0), "depth_camera.height must be an integer >= 1, got 0"),
    (dict(pos_std=(0.1, -0.1, 0.0)), "depth_camera.pos_std must be three finite numbers >= 0"),
    (dict(pitch_deg=(30.0, 20.0)), "depth_camera.pitch_deg must be finite with low <= high, got (30.0, 20.0)"),
    (dict(far=0.0), "depth_camera.far must be a number > 0 (m), got 0.0"),
    (dict(randomize=1), "depth_camera.randomize must be a bool, got 1"),
])
def test_config_errors_name_the_bad_value(bad, message):
    with pytest.raises(ValueError, match=r"^" + message.replace("(", r"\(").replace(")", r"\)")):
        DepthCameraConfig(**bad)


def test_config_from_value_and_mount_errors():
    assert DepthCameraConfig.from_value(None) is None and DepthCameraConfig.from_value(False) is None
    assert DepthCameraConfig.from_value(True) == DepthCameraConfig()
    assert DepthCameraConfig.from_value({"pitch_deg": [23.0, 23.0]}).pitch_deg == (23.0, 23.0)
    with pytest.raises(ValueError, match="unknown fields \\['fov'\\]"):
        DepthCameraConfig.from_value({"fov": 87})
    sim = make_backend("mujoco_batch", build_go2_model(), 1, num_threads=1)
    with pytest.raises(ValueError, match="'FL_thigh' must be a free-floating root body"):
        DepthCamera(sim, DepthCameraConfig(body="FL_thigh"))
    with pytest.raises(ValueError, match="'head' is not a body of the model"):
        DepthCamera(sim, DepthCameraConfig(body="head"))


@pytest.mark.parametrize("roughness", [None, (0.02, 0.06)], ids=["boxes", "height_fields"])
def test_the_ray_parameter_is_the_z_depth_on_every_terrain(roughness):
    """Casting the axis-normalised rays equals casting unit rays and scaling by the cosine."""
    terrain = dict(SMALL_GRID, **({} if roughness is None else {"roughness": roughness}))
    env = ParkourEnv(3, terrain=terrain, num_threads=1, seed=0)
    camera = DepthCamera(env.sim, DepthCameraConfig(height=30, width=40), generator=torch.Generator().manual_seed(0))
    origins, directions = camera.world_rays()
    norm = directions.norm(dim=-1)
    depth = env.sim.cast_rays(origins, directions, exclude_tree=camera.body_id)
    length = env.sim.cast_rays(origins, directions / norm[..., None], exclude_tree=camera.body_id)
    hit = length >= 0
    assert torch.equal(depth >= 0, hit) and hit.float().mean() > 0.5
    torch.testing.assert_close(depth[hit], length[hit] / norm[hit], atol=1e-9, rtol=0)
    assert (env.mj_model.nhfield > 0) == (roughness is not None)


class _LargestTensor(torch.utils._python_dispatch.TorchDispatchMode):
    """The most elements of any tensor an op produced inside the block."""

    def __init__(self):
        super().__init__()
        self.numel = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        for t in out if isinstance(out, (tuple, list)) else (out,):
            if isinstance(t, torch.Tensor):
                self.numel = max(self.numel, t.numel())
        return out


def test_a_capture_casts_blocks_of_rows_with_the_same_image_and_no_whole_batch_ray_tensors():
    # at 6,144 envs one whole-batch cast allocated ~7 GB of (n, 19200, 3) points,
    # directions and normals; in blocks no tensor holds more than the image itself
    num_envs = 3
    sim, whole = _ground_scene(num_envs)
    _place_base(sim, [0.3, -0.2, BASE_HEIGHT], yaw=0.4)
    whole_image = whole.render()
    pixels = whole.num_pixels
    blocks = DepthCamera(sim, FIXED, generator=torch.Generator().manual_seed(0),
                         max_rays_per_cast=num_envs * 160 * 7)  # 7 rows a block: 18 blocks, a shorter last one
    assert blocks.rows_per_cast(num_envs) == 7 and whole.rows_per_cast(num_envs) == 120
    with _LargestTensor() as largest:
        image = blocks.render()
    assert torch.equal(image, whole_image)
    assert largest.numel <= num_envs * pixels  # the (k, R) depths; no (k, R, 3) rays
    some = torch.tensor([0, 2])
    assert torch.equal(blocks.render(some), whole_image[some])
    with pytest.raises(ValueError, match="^max_rays_per_cast must be an integer >= 1, got 0"):
        DepthCamera(sim, FIXED, max_rays_per_cast=0)
