"""The depth camera on mujoco_warp (CPU) against mujoco_batch: the same images to a stated tolerance.

Why the tolerance. mujoco-warp casts in float32, MuJoCo C in float64, and the two
simulations' states differ by their own float32 rounding (``tests/envs/
test_backend_parity.py``: up to ~5e-5 m after 2 s of standing). A float32 ray origin
~50 m from the world origin (the far tiles) resolves ~4e-6 m, and a depth error grows
as 1 / tan of the angle between ray and surface, so ground pixels near the horizon
move most. Measured on 2026-12-17 (4 envs on four box levels, 120 x 160): at reset the
images differed by at most 1.4e-6 m, after 20 standing steps by at most 3.7e-5 m, no
pixel by more than 1e-3 m. 1e-3 m (the pipeline's later blur and resize work at
centimetres) leaves a 25x margin and still catches a misplaced tile, a wrong pose or
angle (each moves whole regions by centimetres or more). A pixel whose ray grazes a
box edge could jump from box to ground between the two; at most 0.1% of the pixels may.

The ray kernel compiles the first time (14 s on two cores, 2026-12-17), then loads from
Warp's cache (``WARP_CACHE_PATH``), as the backend's own kernels do.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

pytest.importorskip("mujoco_warp")

from parkour_torchrl.envs import ParkourEnv  # noqa: E402
from parkour_torchrl.robots import go2  # noqa: E402
from parkour_torchrl.sensors import DepthCamera  # noqa: E402

TOLERANCE_M = 1e-3
MAX_OUTLIERS = 1e-3
NUM_ENVS = 4
# every env on its own box tile, three of them away from the tile the model was compiled at
ENV_KWARGS = dict(num_envs=NUM_ENVS, terrain={"num_rows": 4, "num_cols": 2, "types": ("box",), "weights": (1.0,)},
                  num_threads=1, seed=0, curriculum={"max_init_level": 3})


@pytest.fixture(scope="module")
def env_pair():
    batch = ParkourEnv(**ENV_KWARGS)
    warp = ParkourEnv(**ENV_KWARGS, backend="mujoco_warp", device="cpu")
    return batch, warp


def _assert_same_image(a: torch.Tensor, b: torch.Tensor) -> None:
    assert a.shape == b.shape == (NUM_ENVS, 1, 120, 160) and b.dtype == torch.float32
    off = (a - b).abs() > TOLERANCE_M
    assert off.float().mean() <= MAX_OUTLIERS, f"{int(off.sum())} pixels differ by more than {TOLERANCE_M} m"


def test_warp_images_match_mujoco_batch_at_reset_and_after_steps(env_pair):
    batch, warp = env_pair
    batch.reset()
    warp.reset()
    cameras = [DepthCamera(env.sim, generator=torch.Generator().manual_seed(0)) for env in (batch, warp)]
    assert torch.equal(cameras[0].angles.float(), cameras[1].angles)  # the same draws, in each backend's dtype
    images = [camera.render() for camera in cameras]
    assert ((images[0] > 0.15) & (images[0] < 3.0)).float().mean() > 0.3  # the terrain fills much of the view
    _assert_same_image(*images)
    for _ in range(20):
        for env in (batch, warp):
            env.step(TensorDict(action=torch.zeros(NUM_ENVS, go2.NUM_JOINTS), batch_size=[NUM_ENVS]))
    _assert_same_image(*(camera.render() for camera in cameras))
    # a subset of envs reads the same rows
    ids = torch.tensor([1, 3])
    _assert_same_image(cameras[1].render(ids).repeat(2, 1, 1, 1), cameras[1].render()[ids].repeat(2, 1, 1, 1))


def test_casts_in_chunks_of_rays_give_the_same_images(env_pair, monkeypatch):
    # at 6,144 worlds one mjw.rays launch over a whole image took ~5 GB of inputs and outputs
    from parkour_torchrl.sim.backends import mujoco_warp

    _, warp = env_pair
    warp.reset()
    camera = DepthCamera(warp.sim, generator=torch.Generator().manual_seed(0))
    ids = torch.tensor([0, 2])
    whole, some = camera.render(), camera.render(ids)
    launches = []
    real_rays = warp.sim._mjw.rays
    monkeypatch.setattr(warp.sim, "_mjw", type("mjw", (), {"rays": staticmethod(
        lambda *a: (launches.append(a[2].shape), real_rays(*a))[1]), "kinematics": warp.sim._mjw.kinematics})())
    monkeypatch.setattr(mujoco_warp, "MAX_RAYS_PER_CAST", NUM_ENVS * 5000)  # 4 chunks, a shorter last one
    assert torch.equal(camera.render(), whole) and torch.equal(camera.render(ids), some)
    assert launches[:4] == [(NUM_ENVS, 5000)] * 3 + [(NUM_ENVS, 4200)]


def test_rays_that_may_hit_the_robot_see_it_at_its_current_pose(env_pair):
    """Without the robot excluded, warp runs kinematics first: the base is hit where the state puts it."""
    for env in env_pair:
        env.reset()
        sim = env.sim
        sim.qpos[:, 2] += 0.3  # moved by a write, no forward: the last step's outputs are stale
        top = sim.qpos[:, None, :3] + torch.tensor([0.0, 0.0, 1.0], dtype=sim.dtype)
        down = torch.tensor([0.0, 0.0, -1.0], dtype=sim.dtype).expand(NUM_ENVS, 1, 3)
        dist = sim.cast_rays(top, down)
        torch.testing.assert_close(dist[:, 0], torch.full((NUM_ENVS,), 1.0 - go2.BASE_HALF_SIZE[2], dtype=sim.dtype),
                                   atol=1e-5, rtol=0)


@pytest.mark.slow
def test_rendering_leaves_warp_physics_unchanged():
    def rollout(render: bool) -> torch.Tensor:
        env = ParkourEnv(**ENV_KWARGS, backend="mujoco_warp", device="cpu")
        camera = DepthCamera(env.sim, generator=torch.Generator().manual_seed(0))
        generator = torch.Generator().manual_seed(1)
        td = env.reset()
        states = []
        for _ in range(20):
            td["action"] = 2.0 * (2 * torch.rand(NUM_ENVS, go2.NUM_JOINTS, generator=generator) - 1)
            _, td = env.step_and_maybe_reset(td)
            if render:
                camera.render()
            states.append(torch.cat([env.sim.qpos, env.sim.qvel], dim=1).clone())
        return torch.stack(states)

    assert torch.equal(rollout(True), rollout(False))
