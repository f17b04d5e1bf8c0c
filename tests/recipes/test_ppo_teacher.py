"""The PPO teacher recipe, through Hydra's compose API."""

import importlib.util
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException

from parkour_torchrl.utils import load_checkpoint
from tests.objectives.parkour_env_double import ParkourEnvDouble

ROOT = Path(__file__).parents[2]


def _load_recipe():
    spec = importlib.util.spec_from_file_location("ppo_teacher_recipe", ROOT / "recipes" / "ppo_teacher.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


recipe = _load_recipe()
TINY = ["env.num_envs=4", "algo.steps_per_env=8", "algo.max_iterations=2", "seed=0", "logger=csv",
        "algo.epochs=2", "algo.num_minibatches=2"]


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="ppo_teacher", overrides=list(overrides))


@pytest.fixture
def env_double(monkeypatch):
    """Swap the MuJoCo env for the test double (episodes end exactly at iteration boundaries)."""

    def factory(num_envs, device, seed, **_):
        return ParkourEnvDouble(num_envs=num_envs, device=device, seed=seed, episode_length=8)

    monkeypatch.setattr(recipe, "ParkourEnv", factory)


@pytest.mark.parametrize("model", ["moe", "mlp_small"])
def test_smoke_run_writes_checkpoint_csv_and_curves(tmp_path, model):
    result = recipe.train(_cfg(f"model={model}", *TINY), tmp_path)
    assert len(result["history"]) == 2
    for row in result["history"]:
        for key in ("train/loss_objective", "train/loss_critic", "train/loss_roa", "train/loss_velocity",
                    "rollout/reward", "terrain/mean_level", "time/steps_per_s"):
            assert torch.isfinite(torch.tensor(row[key])), key
    assert ("train/loss_moe_aux" in result["history"][0]) == (model == "moe")
    assert ("moe/expert_00" in result["history"][0]) == (model == "moe")
    assert "train/loss_history" in result["history"][0]  # the ROA history update of iteration 0
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["iteration"] == 1
    assert ckpt["model_config"]["actor_name"] == model and ckpt["config"]["model"]["name"] == model
    scalars = tmp_path / "csv" / f"ppo_teacher_{model}" / "scalars"
    assert (scalars / "train" / "loss_objective.csv").read_text().count("\n") == 2
    assert any((scalars / "reward_terms").glob("*.csv"))
    assert (tmp_path / "learning_curves.png").stat().st_size > 5000


def test_resume_continues_exactly(tmp_path, env_double):
    common = ["model=moe", "noise=false", *TINY[:-3], "logger=csv", "algo.epochs=2", "algo.num_minibatches=2"]
    full = recipe.train(_cfg(*common, "algo.max_iterations=3"), tmp_path / "full")
    first = recipe.train(_cfg(*common, "algo.max_iterations=2"), tmp_path / "part")
    last = tmp_path / "part" / "checkpoints" / "last.pt"
    resumed = recipe.train(_cfg(*common, "algo.max_iterations=3", f"resume={last}"), tmp_path / "resumed")
    assert resumed["start_iteration"] == 2 and len(resumed["history"]) == 1
    assert len(first["history"]) == 2
    expected, got = full["history"][2], resumed["history"][0]
    for key in [k for k in expected if k.startswith(("train/", "rollout/", "episode/", "reward_terms/", "terrain/"))]:
        assert got[key] == pytest.approx(expected[key], rel=1e-5, abs=1e-7), key
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    assert a["iteration"] == b["iteration"] == 2
    for key in a["model"]:
        torch.testing.assert_close(a["model"][key], b["model"][key], rtol=1e-5, atol=1e-6)
    assert a["optimizers"]["ppo"]["param_groups"][0]["lr"] == pytest.approx(b["optimizers"]["ppo"]["param_groups"][0]["lr"])


def test_resume_into_another_model_names_both(tmp_path, env_double):
    recipe.train(_cfg("model=mlp_small", *TINY[:2], "algo.max_iterations=1", "logger=csv"), tmp_path / "a")
    last = tmp_path / "a" / "checkpoints" / "last.pt"
    with pytest.raises(ValueError, match="'mlp_small'.*'mlp_large'"):
        recipe.train(_cfg("model=mlp_large", *TINY[:2], "algo.max_iterations=2", "logger=csv", f"resume={last}"),
                     tmp_path / "b")


@pytest.mark.parametrize("override, field", [("env.num_envs=0", "env.num_envs"), ("model.top_k=0", "model.top_k"),
                                             ("algo.max_iterations=0", "algo.max_iterations")])
def test_nonsense_values_fail_before_the_env_is_built(tmp_path, monkeypatch, override, field):
    def no_env(*args, **kwargs):
        raise AssertionError("the env must not be built")

    monkeypatch.setattr(recipe, "ParkourEnv", no_env)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        recipe.train(_cfg("model=moe", *TINY[:1], override), tmp_path)


@pytest.mark.parametrize("group, bad", [("model", "transformer"), ("env", "nowhere")])
def test_unknown_group_choice_lists_the_options(group, bad):
    with pytest.raises(HydraException, match=r"(?s)Available options.*"):
        _cfg(f"{group}={bad}")


def test_defaults_are_eps_hyperparameters_and_paper_scale_is_one_choice_away():
    cfg = _cfg()
    assert cfg.model.name == "moe" and cfg.env.name == "small" and cfg.logger.kind == "wandb"
    assert cfg.logger.mode == "offline"
    a = cfg.algo
    assert (a.steps_per_env, a.epochs, a.num_minibatches, a.lr, a.target_kl) == (24, 5, 4, 2e-4, 0.01)
    assert (a.clip_epsilon, a.entropy_coeff, a.critic_coeff, a.gamma, a.lmbda, a.max_grad_norm) == (
        0.2, 0.01, 1.0, 0.99, 0.95, 1.0)
    assert (a.roa_max_coeff, a.roa_start, a.roa_ramp, a.history_update_every) == (0.1, 2000, 3000, 20)
    assert _cfg("env=paper").env.num_envs == 6144
