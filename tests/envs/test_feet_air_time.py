"""The optional ``feet_air_time`` reward term (legged_gym ``_reward_feet_air_time``): its value, its counter, its config."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from parkour_torchrl.envs import ParkourEnv, ParkourEnvConfig
from parkour_torchrl.envs import rewards as R
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.step_math import StepMath
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2

from tests.envs.conftest import _state
from tests.envs.test_configs import _env_group

DT = go2.POLICY_DT
DOWN = torch.tensor([0.0, 0.0, 50.0], dtype=torch.float64)  # well above the contact threshold


def _air_time_math(threshold: float) -> StepMath:
    term = R.RewardTerm(R.feet_air_time, 1.0, params={"threshold": threshold})
    return StepMath({"feet_air_time": term}, False, DT, dtype=torch.float64, max_episode_steps=10_000)


def _run(step_math: StepMath, foot0_down: list[bool], command_vel: list[float]) -> torch.Tensor:
    """The unscaled term per step (steps, n) for foot 0 following ``foot0_down`` and the others always down."""
    n = len(command_vel)
    episode = EpisodeState.zeros(n, num_goals=8)
    episode.command_vel = torch.tensor(command_vel, dtype=torch.float64)
    values = []
    for down in foot0_down:
        force = DOWN.repeat(n, 4, 1)
        if not down:
            force[:, 0] = 0.0
        out = step_math(_state(n, foot_force=force), episode, action=torch.zeros(n, 12),
                        default_joint_pos=torch.zeros(12, dtype=torch.float64),
                        feet_on_edge=torch.zeros(n, 4, dtype=torch.bool))
        values.append(out.reward_terms[:, 0] / DT)  # the env scales every term by dt
    return torch.stack(values)


@pytest.mark.parametrize("k", [2, 5, 30])
def test_a_foot_off_for_k_steps_pays_k_dt_minus_threshold_on_landing_and_nothing_else(k):
    threshold = 0.05
    pattern = [True] * 3 + [False] * k + [True] * 4 + [False] * k + [True] * 2
    values = _run(_air_time_math(threshold), pattern, command_vel=[0.5, 0.0, -0.3])
    landings = [3 + k, 3 + k + 4 + k]
    expected = torch.zeros(len(pattern))
    expected[landings] = k * DT - threshold
    torch.testing.assert_close(values[:, 0], expected.double())
    torch.testing.assert_close(values[:, 2], expected.double())  # the command's norm counts, backwards too
    assert torch.all(values[:, 1] == 0)  # no command, no reward (legged_gym: |cmd| > 0.1)


def test_a_single_step_off_the_ground_is_hidden_by_the_contact_filter():
    values = _run(_air_time_math(0.0), [True, False, True, True], command_vel=[0.5])
    assert torch.all(values == 0)


def test_the_paper_terms_leave_the_counter_at_zero():
    math_ = StepMath(R.PAPER_REWARD_TERMS, True, DT, dtype=torch.float64)
    assert not math_.config.track_feet_air_time and _air_time_math(0.5).config.track_feet_air_time
    episode = EpisodeState.zeros(2, num_goals=8)
    force = DOWN.repeat(2, 4, 1)
    force[:, 0] = 0.0
    for _ in range(3):
        math_(_state(2, foot_force=force), episode, action=torch.zeros(2, 12),
              default_joint_pos=torch.zeros(12, dtype=torch.float64), feet_on_edge=torch.zeros(2, 4, dtype=torch.bool))
    assert torch.all(episode.feet_air_time == 0)


def test_the_env_counts_air_time_and_zeroes_it_where_it_places_an_env():
    env = ParkourEnv(num_envs=3, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0,
                     rewards={"feet_air_time": {"weight": 0.5, "params": {"threshold": 0.25}}})
    term = env.reward_terms["feet_air_time"]
    assert (term.weight, term.params) == (0.5, {"threshold": 0.25}) and list(env.reward_terms)[-1] == "feet_air_time"
    td = env.reset()
    generator = torch.Generator().manual_seed(0)
    for _ in range(6):
        td["action"] = torch.rand(3, 12, generator=generator) * 6 - 3  # kicks the feet off the ground
        td = env.step(td)
        assert ("reward_terms", "feet_air_time") in td["next"].keys(include_nested=True)
        td = td["next"]
    air = env.episode.feet_air_time.clone()
    assert (air > 0).any(), air
    env.reset(td.empty().set("_reset", torch.tensor([[True], [False], [False]])))
    assert torch.all(env.episode.feet_air_time[0] == 0)
    assert torch.equal(env.episode.feet_air_time[1:], air[1:])


def test_the_dict_spelling_reaches_the_env_config_from_the_command_line():
    cfg = _env_group("small", "+env.rewards.feet_air_time.weight=0.5", "+env.rewards.feet_air_time.params.threshold=0.25")
    del cfg["name"]
    assert ParkourEnvConfig(**cfg).reward_terms["feet_air_time"].params == {"threshold": 0.25}
    cfg = _env_group("small", "+env.rewards.feet_air_time={weight: 0.125, params: {threshold: 0.4}}")
    del cfg["name"]
    term = ParkourEnvConfig(**cfg).reward_terms["feet_air_time"]
    assert (term.weight, term.params) == (0.125, {"threshold": 0.4})
    term = ParkourEnvConfig(rewards={"feet_air_time": 0.125}).reward_terms["feet_air_time"]  # the default threshold
    assert term.weight == 0.125 and term.params == {} and term(_ctx_of_one_landing(0.5)).item() == pytest.approx(0.02)
    # the recipe hands the env its DictConfig, not a dict
    rewards = OmegaConf.create({"feet_air_time": {"weight": 1.0, "params": {"threshold": 0.3}}})
    assert R.resolve_reward_terms(rewards)["feet_air_time"].params == {"threshold": 0.3}


def _ctx_of_one_landing(air_before: float):
    """The fields feet_air_time reads: foot 0 landing after ``air_before`` s, a forward command."""
    from types import SimpleNamespace

    return SimpleNamespace(feet_air_time=torch.tensor([[air_before, 0.0, 0.0, 0.0]], dtype=torch.float64), dt=DT,
                           contact_filtered=torch.ones(1, 4, dtype=torch.bool), command_vel=torch.tensor([0.5]))


def test_a_params_dict_updates_a_paper_term_and_keeps_its_weight():
    terms = R.resolve_reward_terms({"torques": {"weight": -2e-5}})
    assert terms["torques"].weight == -2e-5
    assert R.resolve_reward_terms({"torques": {}})["torques"] == R.PAPER_REWARD_TERMS["torques"]


@pytest.mark.parametrize("value, match", [
    ({"weight": 1.0, "params": {"threshold": -0.1}}, r"rewards\.feet_air_time\.params\.threshold must be .*>= 0.*-0\.1"),
    ({"weight": 1.0, "params": {"threshold": float("nan")}}, r"threshold must be .*nan"),
    ({"weight": 1.0, "params": {"threshold": "long"}}, r"threshold must be .*'long'"),
    ({"weight": 1.0, "params": {"treshold": 0.2}}, r"unknown \['treshold'\]; feet_air_time takes \['threshold'\]"),
    ({"params": {"threshold": 0.2}}, r"rewards\.feet_air_time\.weight is missing"),
    ({"weight": 1.0, "param": {}}, r"expected the keys weight and params, got \['param', 'weight'\]"),
    ({"weight": 1.0, "params": 0.2}, r"params must be a dict"),
])
def test_a_bad_feet_air_time_setting_is_one_line_naming_it(value, match):
    with pytest.raises(ConfigError, match=match) as info:
        ParkourEnvConfig(num_envs=2, rewards={"feet_air_time": value})
    assert "\n" not in str(info.value)


def test_a_bad_threshold_is_refused_where_the_term_is_made():
    with pytest.raises(ConfigError, match=r"rewards\.feet_air_time\.params\.threshold must be"):
        R.RewardTerm(R.feet_air_time, 1.0, params={"threshold": -1.0})


def test_dict_spelling_of_an_unknown_term_names_it():
    with pytest.raises(ConfigError, match="unknown term 'feet_air_tim'"):
        R.resolve_reward_terms({"feet_air_tim": {"weight": 1.0}})
