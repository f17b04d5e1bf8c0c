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
    assert differ == {"name", "num_envs", "terrain", "randomization", "curriculum", "episode_length_s", "backend"}
    assert {k for k in paper["terrain"] if paper["terrain"][k] != small["terrain"][k]} == {
        "num_rows", "num_cols", "types", "weights", "roughness"}
    del paper["name"]
    assert ParkourEnvConfig(**paper) == ParkourEnvConfig.paper()
    assert ParkourEnvConfig.paper(num_envs=8).num_envs == 8


def test_terms_are_dropped_and_reweighted_from_the_command_line():
    cfg = _env_group("small", "+env.terminations.time_out=null", "+env.rewards.torques=-1e-4", "+env.rewards.feet_edge=null")
    del cfg["name"]
    config = ParkourEnvConfig(**cfg)
    assert "time_out" not in config.termination_terms and "feet_edge" not in config.reward_terms
    assert config.reward_terms["torques"].weight == -1e-4
