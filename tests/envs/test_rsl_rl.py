"""RslRlVecEnv: ParkourEnv under rsl_rl's OnPolicyRunner (issue 26, item 7). Skipped without rsl_rl."""

import pytest
import torch

from parkour_torchrl.envs import ParkourEnv

rsl_rl = pytest.importorskip("rsl_rl")  # the optional extra: pip install -e .[rsl_rl]

from rsl_rl.env import VecEnv  # noqa: E402
from rsl_rl.runners import OnPolicyRunner  # noqa: E402

from parkour_torchrl.envs.rsl_rl import RslRlVecEnv  # noqa: E402

FLAT = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}


def _train_cfg():
    mlp = {"class_name": "MLPModel", "hidden_dims": [32, 32], "activation": "elu"}
    return {
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 2, "learning_rate": 1e-3,
                      "schedule": "adaptive", "desired_kl": 0.01},
        "actor": {**mlp, "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0}},
        "critic": dict(mlp),
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "num_steps_per_env": 8,
        "save_interval": 100,
    }


def test_on_policy_runner_trains_a_few_iterations(tmp_path):
    torch.manual_seed(0)
    env = RslRlVecEnv(ParkourEnv(4, terrain=FLAT, num_threads=1, seed=0, episode_length_s=0.1))
    assert isinstance(env, VecEnv)
    runner = OnPolicyRunner(env, _train_cfg(), log_dir=None, device="cpu")
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(num_learning_iterations=2)
    assert runner.current_learning_iteration == 1
    after = list(runner.alg.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after))  # PPO updated the actor
    assert all(torch.isfinite(p).all() for p in after)


def test_step_resets_finished_envs_and_reports_time_outs():
    # 0.1 s episodes at 50 Hz: every env times out at step 5, and the step hands back
    # the observation of the new episode, as rsl_rl expects
    env = RslRlVecEnv(ParkourEnv(2, terrain=FLAT, num_threads=1, seed=0, episode_length_s=0.1,
                                 random_initial_episode_length=False))
    assert env.max_episode_length == 5
    for step in range(1, 6):
        obs, rewards, dones, extras = env.step(torch.zeros(2, env.num_actions))
    assert dones.tolist() == [1, 1] and extras["time_outs"].tolist() == [True, True]
    assert env.episode_length_buf.tolist() == [0, 0]
    assert set(obs.keys()) == {"policy", "critic"} and obs["policy"].shape == (2, 218)
    assert any(k.startswith("/reward_terms/") for k in extras["log"])


def test_bad_settings_are_named():
    env = ParkourEnv(1, terrain=FLAT, num_threads=1, seed=0)
    with pytest.raises(ValueError, match="has no observation 'nope'"):
        RslRlVecEnv(env, {"policy": ["nope"]})
    with pytest.raises(ValueError, match="actions must have shape"):
        RslRlVecEnv(env).step(torch.zeros(3))
