from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from parkour_torchrl.modules import ACTOR_NAMES, MoEActor, count_parameters, make_actor, make_actor_net

CONF_DIR = Path(__file__).resolve().parents[2] / "conf" / "model"


def composed_model(name: str) -> dict:
    """``model=<name>`` as the recipe composes it: the model dataclass's defaults, then its YAML's differences."""
    with initialize_config_dir(config_dir=str(CONF_DIR.parent), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="ppo_teacher", overrides=[f"model={name}"]).model)


def test_one_config_per_actor_and_one_for_the_users_network():
    assert sorted(p.stem for p in CONF_DIR.glob("*.yaml")) == sorted([*ACTOR_NAMES, "custom"])


@pytest.mark.parametrize("name", ACTOR_NAMES)
def test_config_builds_its_actor(name):
    cfg = composed_model(name)
    assert cfg["name"] == name
    net = make_actor_net(**cfg)
    assert count_parameters(net) == count_parameters(make_actor_net(name))
    assert isinstance(make_actor(**cfg), MoEActor) == (name == "moe")


def test_moe_config_is_the_paper_setting():
    cfg = OmegaConf.create(composed_model("moe"))
    assert (cfg.num_experts, cfg.top_k, cfg.importance_weight, cfg.load_weight) == (16, 4, 0.1, 0.0)
    assert cfg.noisy_gating is True and cfg.noise_activation == "softplus"
