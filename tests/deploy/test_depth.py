import numpy as np
import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl.deploy.depth import DeployDepth, DepthFrameSchedule
from parkour_torchrl.transforms import make_depth_pipeline


def test_deploy_depth_is_the_deploy_pipeline_of_the_env_on_a_raw_frame():
    rng = np.random.default_rng(0)
    frame = rng.uniform(0.05, 4.0, size=(120, 160)).astype(np.float32)
    frame[40:60, 50:90] = 0.8  # a box face: an edge for the blur
    expected = make_depth_pipeline("deploy")(TensorDict(depth=torch.from_numpy(frame)[None, None], batch_size=[1]))
    assert torch.allclose(DeployDepth()(frame), expected["depth"], atol=1e-5)


def test_deploy_depth_converts_units_and_reads_unmeasured_pixels_as_far():
    millimetres = np.full((120, 160), 3000, dtype=np.uint16)
    metres = np.full((120, 160), np.nan, dtype=np.float32)  # nothing measured: far
    assert torch.allclose(DeployDepth(depth_scale=0.001)(millimetres), DeployDepth()(metres))
    assert torch.allclose(DeployDepth()(metres), torch.full((1, 1, 58, 87), 0.5))
    with pytest.raises(ValueError, match="depth_scale"):
        DeployDepth(depth_scale=0.0)


def test_frame_schedule_shows_the_previous_capture_every_update_interval():
    captures = []

    def capture():
        captures.append(len(captures))
        return captures[-1]

    schedule = DepthFrameSchedule(capture, update_interval=5)
    shown = [schedule.reset()] + [schedule.step(t) for t in range(1, 21)]
    # captures after steps 5, 10, 15, 20; each is shown from the next capture on
    assert shown == [0] * 10 + [1] * 5 + [2] * 5 + [3]
    assert len(captures) == 5
