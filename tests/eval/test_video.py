"""The chase-camera video: a few frames at a small size, read back with OpenCV."""

import cv2
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval import ChaseVideo, EvalStep, box_env_kwargs, evaluate_locomotion, zero_action_policy
from parkour_torchrl.eval.box_benchmark import run_box_benchmark
from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms

W, H = 64, 48


def _read(path):
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            return frames, capture.get(cv2.CAP_PROP_FPS)
        frames.append(frame)


def _box_env():
    kwargs = box_env_kwargs({"num_threads": 1}, trials=2)
    return TransformedEnv(ParkourEnv(seed=0, **kwargs), teacher_env_transforms(noise=False))


def test_a_moe_policy_on_the_box_course_gets_its_gates_drawn_beside_the_frame(tmp_path):
    model = TeacherModel("moe")
    with ChaseVideo(tmp_path / "moe.mp4", width=W, height=H, env_index=1) as video:
        run_box_benchmark(_box_env, model.policy, time_limit=0.1, noise=False, observer=video)
    frames, fps = _read(tmp_path / "moe.mp4")
    assert len(frames) == 5 and fps == pytest.approx(50.0)
    # the frame, then a panel of 16 gate bars (at least 8 px each)
    assert frames[0].shape == (H, W + 16 * 8, 3)
    assert frames[0][:, :W].std() > 5  # a rendered scene, not a blank image


def test_a_policy_without_gates_or_depth_gives_the_bare_frame_and_every_skips_steps(tmp_path):
    with ChaseVideo(tmp_path / "zero.mp4", width=W, height=H, every=2) as video:
        evaluate_locomotion(_box_env, zero_action_policy(), seconds=0.2, observer=video)
    frames, fps = _read(tmp_path / "zero.mp4")
    assert video.frames == len(frames) == 5 and fps == pytest.approx(25.0)
    assert frames[0].shape == (H, W, 3)


def test_the_clip_ends_with_the_filmed_envs_episode(tmp_path):
    from parkour_torchrl.envs import ParkourEnv

    flat = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
    # env 1's episode times out after 0.1 s of the 0.3 s evaluated (every env's does: one episode length)
    make_env = lambda: ParkourEnv(2, terrain=flat, num_threads=1, seed=0, episode_length_s=0.1)  # noqa: E731
    with ChaseVideo(tmp_path / "short.mp4", env_index=1, width=W, height=H) as video:
        evaluate_locomotion(make_env, zero_action_policy(), seconds=0.3, observer=video)
    assert video.frames == len(_read(tmp_path / "short.mp4")[0]) == 5


def test_the_depth_image_is_drawn_at_the_frame_height(tmp_path):
    env = _box_env()
    env.reset()
    depth = torch.linspace(0, 1, 87).expand(2, 1, 58, 87)  # dark on the left, bright on the right
    step_td = TensorDict({"depth": depth, "moe": {"gates": torch.full((2, 16), 1 / 16)}}, [2])
    video = ChaseVideo(tmp_path / "depth.mp4", width=W, height=H)
    video(EvalStep(step=1, td=step_td, env=env, active=torch.ones(2, dtype=torch.bool)))
    video.close()
    frames, _ = _read(tmp_path / "depth.mp4")
    depth_width = H * 87 // 58
    assert frames[0].shape == (H, W + depth_width + 16 * 8, 3)
    panel = frames[0][:, W:W + depth_width].astype(np.float64)
    assert panel[:, -4:].mean() > panel[:, :4].mean() + 50  # the image's gradient: dark to bright along x
    env.close()


def test_bad_video_settings_are_refused():
    with pytest.raises(ConfigError, match="^video width must be an integer >= 1, got 0"):
        ChaseVideo("x.mp4", width=0)
    with pytest.raises(ConfigError, match="^video fps must be a number > 0 or None"):
        ChaseVideo("x.mp4", fps=-1)


def test_the_panelled_video_goes_through_torchrls_video_recorder_to_a_logger(tmp_path):
    from torchrl.record.loggers import CSVLogger

    logger = CSVLogger("run", log_dir=str(tmp_path), video_format="pt")
    model = TeacherModel("moe")
    with ChaseVideo(tmp_path / "unused.mp4", width=W, height=H, env_index=1, logger=logger, tag="box") as video:
        run_box_benchmark(_box_env, model.policy, time_limit=0.1, noise=False, observer=video)
    assert not (tmp_path / "unused.mp4").exists()
    clip = torch.load(tmp_path / "run" / "videos" / "box_0.pt")
    assert clip.shape == (1, 5, 3, H, W + 16 * 8) and clip.dtype == torch.uint8  # frame + gate panel, T C H W
    assert clip[0, 0, :, :, :W].float().std() > 5
