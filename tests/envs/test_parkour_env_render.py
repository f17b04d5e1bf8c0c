"""ParkourEnv.render: the chase camera TorchRL's PixelRenderTransform and VideoRecorder call (issue 26, item 4)."""

import numpy as np
import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.record import PixelRenderTransform, VideoRecorder
from torchrl.record.loggers import CSVLogger

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError

FLAT = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}


@pytest.fixture(scope="module")
def env():
    env = ParkourEnv(2, terrain=FLAT, num_threads=1, seed=0)
    env.reset()
    return env


def test_render_is_an_rgb_array_of_the_chosen_envs_side_by_side(env):
    one = env.render(1, width=40, height=30)
    assert one.shape == (30, 40, 3) and one.dtype == np.uint8 and one.std() > 5  # a scene, not a blank frame
    both = env.render([0, 1], width=40, height=30)
    assert both.shape == (30, 80, 3)
    np.testing.assert_array_equal(both[:, 40:], one)
    with pytest.raises(ConfigError, match="render env index"):
        env.render(2, width=40, height=30)


def test_the_camera_follows_the_base(env):
    before = env.render(0, width=40, height=30)
    env.rollout(10)  # the robot falls and moves: the camera follows, the picture changes
    assert not np.array_equal(before, env.render(0, width=40, height=30))


def test_pixel_render_transform_and_video_recorder_record_the_env(tmp_path):
    logger = CSVLogger("run", log_dir=str(tmp_path), video_format="pt")
    env = TransformedEnv(ParkourEnv(2, terrain=FLAT, num_threads=1, seed=0),
                         Compose(PixelRenderTransform(env_ids=0, width=32, height=24), VideoRecorder(logger, tag="chase")))
    env.rollout(3)
    env.transform[-1].dump()
    clip = torch.load(tmp_path / "run" / "videos" / "chase_0.pt")
    assert clip.shape == (1, 4, 3, 24, 32)  # the reset frame and 3 steps
