"""examples/custom_termination.py: a termination defined outside the package ends the env's episodes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl.envs import ParkourEnv, TerminationContext
from parkour_torchrl.robots import go2
from tests.examples.test_custom_reward_term import standing_state

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "custom_termination.py"
FLAT = {"num_rows": 2, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
SETTINGS = dict(num_envs=2, terrain=FLAT, num_threads=1, randomization={"push_interval_s": None}, seed=0)


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("custom_termination_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_term_is_a_function_of_a_hand_built_context(example):
    state = standing_state(torch.tensor([[3.0, 1.5, 0.3], [3.0, 0.5, 0.3], [3.0, -1.2, 0.3]], dtype=torch.float64))
    ctx = TerminationContext(state, spawn=torch.zeros(3, 3, dtype=torch.float64), episode_step=torch.zeros(3, dtype=torch.long),
                             max_episode_steps=1000, goals_passed=torch.zeros(3, dtype=torch.bool))
    assert example.OFF_COURSE(ctx).tolist() == [True, False, True]
    assert example.strayed_off_course(ctx, max_offset=2.0).tolist() == [False, False, False]


def _step_after_moving_env_0_sideways(env: ParkourEnv, offset: float) -> TensorDict:
    env.reset()
    env.sim.qpos[0, env.indices.base_qpos + 1] += offset
    return env.step(TensorDict({"action": torch.zeros(2, go2.NUM_JOINTS)}, batch_size=[2]))["next"]


def test_the_env_ends_episodes_of_robots_off_course_and_only_those(example):
    custom, default = example.make_env(**SETTINGS), ParkourEnv(**SETTINGS)
    assert list(custom.termination_terms)[-1] == "off_course"
    strayed = _step_after_moving_env_0_sideways(custom, 1.5)
    assert strayed["terminated"].squeeze(-1).tolist() == [True, False] and not strayed["truncated"].any()
    # the EP terminations alone let the same robot go on
    assert not _step_after_moving_env_0_sideways(default, 1.5)["done"].any()
    assert not _step_after_moving_env_0_sideways(custom, 0.5)["done"].any()  # within max_offset


def test_the_main_block_runs(example, capsys):
    example.main(num_envs=2, steps=3)
    assert "off_course" in capsys.readouterr().out
