from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from parkour_torchrl.envs import ParkourEnv, ParkourEnvConfig

CONF = Path(__file__).resolve().parents[2] / "conf"


def _env_group(name: str, *overrides: str) -> dict:
    """conf/env/<name>.yaml as Hydra composes it for the teacher recipe (its defaults list applied)."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="ppo_teacher", overrides=[f"env={name}", *overrides])
    return OmegaConf.to_container(cfg.env)


@pytest.mark.parametrize("name", ["small", "paper"])
def test_env_config_keys_are_parkour_env_arguments(name):
    cfg = _env_group(name)
    assert cfg.pop("name") == name
    cfg["num_envs"] = 2  # the figures are checked, not the size
    if name == "paper":
        cfg["terrain"] = {**cfg["terrain"], "num_rows": 2, "num_cols": 5}
    env = ParkourEnv(**cfg, device="cpu", seed=0)
    td = env.rollout(2)
    assert td.batch_size == (2, 2)


def test_paper_yaml_is_small_with_its_differences_and_equals_the_paper_preset():
    small, paper = _env_group("small"), _env_group("paper")
    differ = {key for key in paper if paper[key] != small[key]}
    assert differ == {"name", "num_envs", "terrain", "randomization", "curriculum", "episode_length_s", "backend",
                      "rewards", "termination_penalty", "goal_reach_radius"}
    assert {k for k in paper["terrain"] if paper["terrain"][k] != small["terrain"][k]} == {
        "num_rows", "num_cols", "types", "weights", "roughness"}
    del paper["name"]
    # paper.yaml restates Table III's weight for each term small.yaml departs from: the same terms as .paper()'s
    assert set(paper["rewards"]) == set(small["rewards"])
    assert ParkourEnvConfig(**paper).reward_terms == ParkourEnvConfig.paper().reward_terms
    assert ParkourEnvConfig(**{**paper, "rewards": {}}) == ParkourEnvConfig.paper()
    assert ParkourEnvConfig.paper(num_envs=8).num_envs == 8


def test_terms_are_dropped_and_reweighted_from_the_command_line():
    cfg = _env_group("small", "+env.terminations.time_out=null", "+env.rewards.torques=-1e-4", "+env.rewards.feet_edge=null")
    del cfg["name"]
    config = ParkourEnvConfig(**cfg)
    assert "time_out" not in config.termination_terms and "feet_edge" not in config.reward_terms
    assert config.reward_terms["torques"].weight == -1e-4


def _algo(env: str, *overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="ppo_teacher", overrides=[f"env={env}", *overrides]).algo)


def test_each_env_brings_its_own_ppo_settings_paper_eps_and_small_the_cpu_preset():
    paper, small = _algo("paper"), _algo("small")
    # EP's LeggedRobotCfgPPO (and extreme-parkour's): what env=paper trains with
    assert {k: paper[k] for k in ("epochs", "num_minibatches", "lr", "adaptive_kl", "target_kl", "init_action_std",
                                  "gamma", "lmbda", "clip_epsilon", "entropy_coeff")} == {
        "epochs": 5, "num_minibatches": 4, "lr": 2e-4, "adaptive_kl": True, "target_kl": 0.01, "init_action_std": 1.0,
        "gamma": 0.99, "lmbda": 0.95, "clip_epsilon": 0.2, "entropy_coeff": 0.01}
    assert {k for k in paper if paper[k] != small[k]} == {"max_iterations", "epochs", "adaptive_kl", "lr",
                                                          "init_action_std"}
    assert _algo("paper", "algo=small") == small  # any env with the CPU preset's PPO


def test_equal_settings_compare_equal_however_many_defaults_are_written():
    # a config group lists every terrain and curriculum field, a call only a few
    short = ParkourEnvConfig(terrain={"num_rows": 4}, curriculum={"max_init_level": 0})
    full = ParkourEnvConfig(terrain={"num_rows": 4, "tile_length": 18.0, "roughness": (0.0, 0.0)},
                            curriculum={"max_init_level": 0, "promote_distance_ratio": 0.8})
    assert short == full and ParkourEnvConfig() == ParkourEnvConfig(terrain={}, curriculum=True)


def test_every_env_field_can_be_set_from_the_command_line():
    # the group starts from ParkourEnvConfig's defaults, so a field small.yaml does not list is there to set
    cfg = _env_group("small", "env.nconmax=128", "env.terrain.platform_length=3.0", "env.randomization.push_vel_xy=0.3")
    config = ParkourEnvConfig(**{k: v for k, v in cfg.items() if k != "name"})
    assert config.nconmax == 128 and config.terrain["platform_length"] == 3.0
    assert config.randomization.push_vel_xy == 0.3 and config.randomization.com_offset == (-0.05, 0.05)
