import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from parkour_torchrl.eval import random_policy_metrics
from parkour_torchrl.eval.baseline import gaussian_random_policy


def test_gaussian_policy_has_the_requested_std():
    policy = gaussian_random_policy(std=0.5, generator=torch.Generator().manual_seed(0))
    action = policy(TensorDict({}, [4000]))["action"]
    assert action.shape == (4000, 12)
    assert abs(action.std().item() - 0.5) < 0.01 and abs(action.mean().item()) < 0.01


def test_gaussian_policy_rejects_non_positive_std():
    with pytest.raises(ValueError, match="std"):
        gaussian_random_policy(std=0.0)


def test_random_policy_metrics_on_the_parkour_env_are_those_training_logs():
    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.modules.teacher import teacher_env_transforms

    env = TransformedEnv(ParkourEnv(num_envs=8, seed=0, terrain={"num_rows": 2, "num_cols": 6}),
                         teacher_env_transforms())
    metrics = random_policy_metrics(env, iterations=3, steps_per_env=24, seed=0)
    assert {"rollout/reward", "reward_terms/tracking_goal_vel", "terrain/mean_level"} <= metrics.keys()
    # A random policy falls: episodes end within the 72 steps, so return and length exist.
    assert 0 < metrics["episode/length"] < 72
    again = random_policy_metrics(
        TransformedEnv(ParkourEnv(num_envs=8, seed=0, terrain={"num_rows": 2, "num_cols": 6}), teacher_env_transforms()),
        iterations=3, steps_per_env=24, seed=0)
    assert again["rollout/reward"] == metrics["rollout/reward"]  # seeded: repeats exactly
