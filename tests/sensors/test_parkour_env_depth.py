"""ParkourEnv(depth_camera=...): the "depth" key, its 10 Hz refresh with one capture of lag, and unchanged physics."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2

SMALL = {"num_rows": 2, "num_cols": 6}


def _env(depth_camera, num_envs: int = 4, **kwargs) -> ParkourEnv:
    return ParkourEnv(num_envs, terrain=SMALL, num_threads=1, seed=0, depth_camera=depth_camera, **kwargs)


def test_spec_and_rollout_hold_the_depth_image():
    env = _env(True)
    spec = env.observation_spec["depth"]
    assert spec.shape == (4, 1, 120, 160) and spec.dtype == torch.float32
    td = env.rollout(6)
    depth = td["next", "depth"]
    assert depth.shape == (4, 6, 1, 120, 160) and depth.dtype == torch.float32
    assert ((depth > 0.15) & (depth < 3.0)).float().mean() > 0.3 and (depth == 3.0).any()  # ground and "nothing"
    small = _env({"height": 12, "width": 16})
    check_env_specs(small, seed=0)


def test_frames_refresh_every_five_steps_and_lag_one_capture():
    env = _env({"height": 12, "width": 16}, num_envs=2, curriculum=False)
    captures = []
    render = env.depth_camera.render

    def spy(env_ids=None):
        image = render(env_ids)
        if env_ids is None:
            captures.append(image.clone())
        return image

    env.depth_camera.render = spy
    td = env.reset()
    first = td["depth"].clone()
    assert len(captures) == 1 and torch.equal(first, captures[0])  # a reset shows its own first frame at once
    seen = []
    for _ in range(15):
        td["action"] = torch.zeros(2, go2.NUM_JOINTS)
        out, td = env.step_and_maybe_reset(td)
        assert not out["next", "done"].any()
        seen.append(out["next", "depth"])
    # captures at global steps 5, 10, 15; each hands out the one before
    assert len(captures) == 4
    for step, frame in enumerate(seen, start=1):
        expected = captures[(step // 5) - 1] if step >= 5 else first
        assert torch.equal(frame, expected), step
    assert not torch.equal(captures[1], captures[0])  # the robot moved: the frames differ


def test_camera_on_physics_equals_camera_off_and_poses_are_redrawn_at_reset():
    def rollout(depth_camera) -> tuple[torch.Tensor, ParkourEnv, list]:
        env = _env(depth_camera)
        generator = torch.Generator().manual_seed(1)
        td = env.reset()
        states, angles = [], []
        for _ in range(40):  # random actions: falls and partial resets
            td["action"] = 2.0 * (2 * torch.rand(4, go2.NUM_JOINTS, generator=generator) - 1)
            out, td = env.step_and_maybe_reset(td)
            states.append(torch.cat([env.sim.qpos, out["next", "reward"].double()], dim=1).clone())
            if env.depth_camera is not None:
                angles.append((out["next", "done"].squeeze(-1), env.depth_camera.angles.clone()))
        return torch.stack(states), env, angles

    with_camera, env, angles = rollout({"height": 12, "width": 16})
    without, _, _ = rollout(None)
    assert torch.equal(with_camera, without)
    reset_seen = False
    for (done, now), (_, before) in zip(angles[1:], angles[:-1]):
        changed = (now != before).any(dim=1)
        assert torch.equal(changed, done)  # only the envs reset at that step drew a new mount
        reset_seen |= bool(done.any())
    assert reset_seen


def test_bad_camera_settings_are_config_errors():
    with pytest.raises(ConfigError, match=r"depth_camera.pitch_deg must be finite with low <= high"):
        _env({"pitch_deg": (30.0, 20.0)})
    with pytest.raises(ConfigError, match=r"depth_camera must be a bool, a DepthCameraConfig"):
        _env("yes")


def test_the_papers_depth_pipeline_runs_on_the_env_through_partial_resets():
    from torchrl.envs import TransformedEnv

    from parkour_torchrl.transforms import make_depth_pipeline

    env = TransformedEnv(_env(True, num_envs=4), make_depth_pipeline("train", seed=0))
    assert env.observation_spec["depth"].shape == (4, 1, 58, 87)
    generator = torch.Generator().manual_seed(1)
    td = env.reset()
    resets = 0
    for _ in range(40):  # the rollout of the physics test above: envs fall and reset
        td["action"] = 2.0 * (2 * torch.rand(4, go2.NUM_JOINTS, generator=generator) - 1)
        out, td = env.step_and_maybe_reset(td)
        resets += int(out["next", "done"].sum())
        assert td["depth"].shape == (4, 1, 58, 87) and td["depth"].abs().max() <= 0.5
    assert resets > 0
