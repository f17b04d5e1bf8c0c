"""The deterministic locomotion evaluation on small ParkourEnvs."""

import inspect

import pytest
import torch
from torchrl.envs import EnvBase, TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval import evaluate_locomotion, zero_action_policy
from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms

FLAT = {"num_rows": 1, "num_cols": 2, "types": ["flat"], "weights": [1.0]}
GRID = {"num_rows": 2, "num_cols": 6}
L = 4.8  # the action clip
# Front thighs forward and calves folded, rear legs the other way: measured to tip 3 of
# the 4 robots of GRID (seed 0) over within about 1 s.
TIPPING_ACTION = torch.tensor([0, L, -L, 0, L, -L, 0, -L, L, 0, -L, L])


def _env(num_envs=4, terrain=GRID, **kwargs):
    return TransformedEnv(ParkourEnv(num_envs=num_envs, terrain=terrain, num_threads=1, seed=0, **kwargs),
                          teacher_env_transforms(noise=False))


class CountingPolicy:
    """A constant action, counting its calls."""

    def __init__(self, action):
        self.action, self.calls = action, 0

    def __call__(self, td):
        self.calls += 1
        td.set("action", self.action.expand(*td.batch_size, 12).clone())
        return td


def test_zero_actions_stand_still_without_falling_on_flat_ground():
    # conf/env/small.yaml's COM offsets (+-5 cm): the paper's +-20 cm tip some standing robots over.
    # Settling from the reset's joint noise moves a robot by a few cm (measured 2-8 cm, 16 envs).
    env = lambda: _env(terrain=FLAT, randomization={"com_offset": (-0.05, 0.05)})  # noqa: E731
    result = evaluate_locomotion(env, zero_action_policy(), seconds=2.0)
    per_env = result["per_env"]
    assert result["num_envs"] == 4 and len(per_env["forward_distance"]) == 4
    assert max(abs(d) for d in per_env["forward_distance"]) < 0.1
    assert result["mean"]["fall_fraction"] == 0.0 and not any(per_env["fell"])
    assert per_env["time_survived"] == [2.0] * 4 and per_env["end"] == ["running"] * 4
    assert per_env["terrain_type"] == ["flat"] * 4 and result["by_terrain_type"]["flat"]["num_envs"] == 4


def test_a_large_constant_action_makes_robots_fall_and_stops_counting_them_there():
    result = evaluate_locomotion(lambda: _env(), CountingPolicy(TIPPING_ACTION), seconds=2.0)
    per_env = result["per_env"]
    assert result["mean"]["fall_fraction"] > 0
    for fell, end, survived in zip(per_env["fell"], per_env["end"], per_env["time_survived"]):
        assert fell == (end == "fall")
        assert (survived < 2.0) if fell else (survived == 2.0)
    assert set(per_env["terrain_type"]) <= {"box", "step", "gap", "hurdle", "pads", "flat"}
    assert result["mean"]["fall_fraction"] == pytest.approx(sum(per_env["fell"]) / 4)


def test_each_env_counts_its_first_episode_only():
    # 0.5 s episodes in a 2 s evaluation: every env times out once, and is not counted after.
    policy = CountingPolicy(torch.zeros(12))
    env = _env(terrain=FLAT, episode_length_s=0.5)
    levels, counters = env.base_env.terrain_levels, env.base_env.curriculum.state_dict()
    result = evaluate_locomotion(env, policy, seconds=2.0)
    assert result["per_env"]["end"] == ["time_out"] * 4 and not any(result["per_env"]["fell"])
    assert result["per_env"]["time_survived"] == [0.5] * 4 and result["mean"]["time_survived"] == 0.5
    assert policy.calls == 25  # stops once every env has ended: 0.5 s of 20 ms steps
    # the curriculum did not move anyone, nor count a promotion
    assert torch.equal(env.base_env.terrain_levels, levels) and env.base_env.curriculum.state_dict() == counters
    assert env.base_env.curriculum_enabled


def test_the_policy_acts_with_its_mean_and_repeats_exactly():
    model = TeacherModel("mlp_small")
    model.train()
    a = evaluate_locomotion(lambda: _env(), model.policy, seconds=0.5)
    b = evaluate_locomotion(lambda: _env(), model.policy, seconds=0.5)
    assert a["per_env"] == b["per_env"]  # sampled actions (std 1) would differ
    assert model.policy.training  # its mode is given back
    zero = evaluate_locomotion(lambda: _env(), zero_action_policy(), seconds=0.5)
    for key in ("terrain_type", "terrain_row", "terrain_col"):  # the same envs for policy and baseline
        assert zero["per_env"][key] == a["per_env"][key]


def test_spread_levels_visit_every_row_and_leave_the_env_as_it_was():
    env = _env(num_envs=6, terrain={"num_rows": 2, "num_cols": 3}, curriculum={"max_init_level": 0})
    result = evaluate_locomotion(env, zero_action_policy(), seconds=0.1, levels="spread")
    assert result["per_env"]["terrain_row"] == [0, 1, 0, 1, 0, 1]
    assert result["per_env"]["terrain_col"] == [0, 0, 1, 1, 2, 2]
    assert env.base_env.terrain_levels.tolist() == [0] * 6


@pytest.mark.skipif("random_initial_episode_length" not in inspect.signature(ParkourEnv.__init__).parameters,
                    reason="this ParkourEnv has no random initial episode lengths")
def test_episodes_start_at_step_zero_in_an_env_built_with_random_initial_lengths():
    env = _env(terrain=FLAT, episode_length_s=1.0, random_initial_episode_length=True)
    result = evaluate_locomotion(env, zero_action_policy(), seconds=1.0)
    assert result["per_env"]["time_survived"] == [1.0] * 4


@pytest.mark.parametrize("kwargs, field", [({"seconds": 0.0}, "seconds"), ({"seed": -1}, "seed"),
                                           ({"levels": "hardest"}, "levels")])
def test_bad_arguments_are_refused_before_the_env_is_built(kwargs, field):
    def no_build():
        raise AssertionError("nothing may be built")

    with pytest.raises(ConfigError, match=f"^{field} must be"):
        evaluate_locomotion(no_build, zero_action_policy(), **kwargs)


def test_an_env_without_a_parkour_env_is_refused():
    class NotParkour(EnvBase):
        def __init__(self):
            super().__init__(batch_size=[1])

        def _reset(self, td):  # pragma: no cover
            raise NotImplementedError

        def _step(self, td):  # pragma: no cover
            raise NotImplementedError

        def _set_seed(self, seed):  # pragma: no cover
            pass

    with pytest.raises(ConfigError, match="needs a ParkourEnv"):
        evaluate_locomotion(NotParkour(), zero_action_policy())
