"""ParkourEnvConfig: the env's settings, defaults and checks in one frozen object, the same env as keyword arguments."""

import dataclasses

import pytest
import torch

from parkour_torchrl.envs import PAPER_REWARD_TERMS, ParkourEnv, ParkourEnvConfig, RewardTerm, TerminationTerm
from parkour_torchrl.envs.rewards import tracking_goal_vel
from parkour_torchrl.envs.terminations import roll_exceeded
from parkour_torchrl.errors import ConfigError

GRID = {"num_rows": 2, "num_cols": 6}


def test_a_config_and_the_same_keyword_arguments_build_the_same_env():
    config = ParkourEnvConfig(num_envs=3, terrain=GRID, num_threads=1, seed=0, rewards={"torques": -1e-4})
    a, b = ParkourEnv(config=config), ParkourEnv(3, terrain=GRID, num_threads=1, seed=0, rewards={"torques": -1e-4})
    assert a.config == b.config and a.reward_scales == b.reward_scales
    torch.manual_seed(0)
    first = a.rollout(5, break_when_any_done=False)
    torch.manual_seed(0)
    assert (first == b.rollout(5, break_when_any_done=False)).all()
    # keyword arguments beside a config replace its fields, the rest is kept
    c = ParkourEnv(config=config, num_envs=2, seed=1)
    assert (c.num_envs, c.initial_seed, c.reward_scales["torques"]) == (2, 1, -1e-4)


def test_the_config_is_frozen_and_checked_when_made():
    config = ParkourEnvConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.num_envs = 4
    assert config.replace(num_envs=4).num_envs == 4 and config.num_envs == 16
    assert ParkourEnvConfig(**ParkourEnvConfig.paper().to_kwargs()) == ParkourEnvConfig.paper()  # normalised values round-trip
    with pytest.raises(ConfigError, match="^max_roll must be a finite number > 0, got True$"):
        ParkourEnvConfig(max_roll=True)  # a bool is not a number
    with pytest.raises(ConfigError, match="^num_envs must be an integer >= 1, got 2.0$"):
        ParkourEnvConfig(num_envs=2.0)
    with pytest.raises(ConfigError, match="^min_base_height must be a finite number, got nan$"):
        ParkourEnvConfig(min_base_height=float("nan"))
    with pytest.raises(ConfigError, match="^feet_edge_min_difficulty must be a finite number >= 0, got -0.1$"):
        ParkourEnvConfig(feet_edge_min_difficulty=-0.1)
    with pytest.raises(ConfigError, match="no setting 'num_env'"):
        ParkourEnv(num_env=2)
    with pytest.raises(ConfigError, match="reset_joint_noise"):
        ParkourEnvConfig(reset_joint_noise=(0.5, 0.1))
    assert ParkourEnvConfig(reset_joint_noise=[0, 0]).reset_joint_noise is None


def test_reward_and_termination_settings_resolve_over_the_default_sets():
    mine = RewardTerm(tracking_goal_vel, 2.0)
    config = ParkourEnvConfig(rewards={"torques": -2e-5, "feet_edge": None, "mine": mine}, max_roll=1.0,
                              terminations={"time_out": None, "tilted": TerminationTerm(roll_exceeded, {"limit": 0.5})})
    assert list(config.reward_terms) == [*(n for n in PAPER_REWARD_TERMS if n != "feet_edge"), "mine"]
    assert config.reward_terms["torques"].weight == -2e-5 and config.reward_terms["mine"] is mine
    assert config.termination_terms["roll_exceeded"].params == {"limit": 1.0}  # the config's limit fills EP's term
    assert "time_out" not in config.termination_terms and list(config.termination_terms)[-1] == "tilted"
    with pytest.raises(ConfigError, match="unknown term 'mine'"):
        ParkourEnvConfig(rewards={"mine": 1.0})
    with pytest.raises(ConfigError, match="rewards.torques must be a finite number"):
        ParkourEnvConfig(rewards={"torques": "lots"})
    one, other = (RewardTerm(tracking_goal_vel, 1.0, inputs={"x": lambda env, state: state.yaw}) for _ in range(2))
    with pytest.raises(ConfigError, match="input 'x'"):
        ParkourEnvConfig(rewards={"one": one, "other": other})


def test_dropping_a_default_termination_changes_the_env():
    from tensordict import TensorDict

    flat = {"num_rows": 2, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
    env = ParkourEnv(2, terrain=flat, num_threads=1, seed=0, randomization={"push_interval_s": None},
                     terminations={"roll_exceeded": None, "pitch_exceeded": None})
    env.reset()
    env.sim.qpos[0, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64)  # upside down
    out = env.step(TensorDict({"action": torch.zeros(2, 12)}, batch_size=[2]))["next"]
    assert not out["done"].any()  # the default env terminates it (test_parkour_env)


def test_the_env_keeps_its_termination_limits_in_its_terms_only():
    env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0, max_roll=1.0)
    assert env.termination_terms["roll_exceeded"].params == {"limit": 1.0}
    # no second copy on the env that a reader could take for the one the terms apply
    assert [name for name in ("max_roll", "max_pitch", "min_base_height") if hasattr(env, name)] == []
