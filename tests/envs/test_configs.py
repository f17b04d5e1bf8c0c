from pathlib import Path

import pytest
import yaml

from parkour_torchrl.envs import ParkourEnv

CONF = Path(__file__).resolve().parents[2] / "conf" / "env"


@pytest.mark.parametrize("name", ["small", "paper"])
def test_env_config_keys_are_parkour_env_arguments(name):
    cfg = yaml.safe_load((CONF / f"{name}.yaml").read_text())
    assert cfg.pop("name") == name
    cfg["num_envs"] = 2  # the figures are checked, not the size
    if name == "paper":
        cfg["terrain"] = {**cfg["terrain"], "num_rows": 2, "num_cols": 5}
    env = ParkourEnv(**cfg, device="cpu", seed=0)
    td = env.rollout(2)
    assert td.batch_size == (2, 2)
