"""Lift the sim-to-real transforms into your own TorchRL pipeline.

Two envs that have nothing to do with parkour, from TorchRL's test utilities:

1. a state-based env (``ContinuousActionVecMockEnv``): the actor gets a noisy
   copy of the observation with a 4-frame history, the critic keeps the clean
   one; an evaluation rollout runs with the noise switched off;
2. an image env (``ContinuousActionConvMockEnv``) whose pixels we read as metric
   depth: the paper's depth pipeline, resized for a smaller camera, runs on two
   envs batched in a ``SerialEnv`` and feeds a TorchRL collector.

Both pass ``check_env_specs``. Run::

    python examples/custom_pipeline.py
"""

from __future__ import annotations

import torch
from torchrl.collectors import Collector
from torchrl.envs import CatFrames, Compose, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.testing.mocking_classes import ContinuousActionConvMockEnv, ContinuousActionVecMockEnv

from parkour_torchrl.transforms import (
    ObservationNoise,
    disable_noise,
    make_depth_pipeline,
    set_noise_seed,
    stochastic_transforms,
)


def state_pipeline() -> None:
    env = TransformedEnv(
        ContinuousActionVecMockEnv(),
        Compose(
            # One std per element of the 7-dim observation; the clean value stays for the critic.
            ObservationNoise(
                in_keys=["observation"],
                out_keys=["actor_observation"],
                std=torch.linspace(0.01, 0.1, 7),
            ),
            CatFrames(N=4, dim=-1, in_keys=["actor_observation"], out_keys=["actor_history"]),
            StepCounter(),
        ),
    )
    check_env_specs(env)
    env.set_seed(0)
    set_noise_seed(env, 0)
    train = env.rollout(20)
    gap = (train["actor_observation"] - train["observation"]).std().item()
    print(f"[state] train rollout {tuple(train.batch_size)}, actor history {tuple(train['actor_history'].shape)}, "
          f"noise std {gap:.3f}")

    with disable_noise(env) as switched:
        evaluation = env.rollout(20)
    identical = torch.equal(evaluation["actor_observation"], evaluation["observation"])
    print(f"[state] eval rollout with {len(switched)} stochastic transform(s) off: actor obs == clean obs: {identical}")


def depth_pipeline() -> None:
    def make_camera_env():
        # The mock's pixels play the role of metric depth on a 96 x 96 camera.
        return ContinuousActionConvMockEnv(pixel_shape=[1, 96, 96])

    depth = make_depth_pipeline(
        "train",
        in_keys=["pixels"],
        out_keys=["depth_processed"],
        crop_left=8,
        crop_right=8,
        crop_bottom=8,
        out_height=48,
        out_width=64,
    )
    env = TransformedEnv(SerialEnv(2, make_camera_env), depth)
    check_env_specs(env)
    env.set_seed(0)
    set_noise_seed(env, 0)
    print(f"[depth] steps: {[type(t).__name__ for t in env.transform]}")
    print(f"[depth] stochastic: {[type(t).__name__ for t in stochastic_transforms(env)]}")

    collector = Collector(env, policy=None, frames_per_batch=8, total_frames=16)
    for i, batch in enumerate(collector):
        images = batch["next", "depth_processed"]
        print(f"[depth] batch {i}: {tuple(images.shape)} in [{images.min():.3f}, {images.max():.3f}]")
    collector.shutdown()  # also closes the env


if __name__ == "__main__":
    state_pipeline()
    depth_pipeline()
