"""examples/custom_reward_term.py: a reward term defined outside the package, with an input of its own, changes the env's reward."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from parkour_torchrl.envs import ParkourEnv, RewardContext
from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.robots import go2

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "custom_reward_term.py"
SETTINGS = dict(num_envs=4, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, clip_reward_at_zero=False,
                randomization={"push_interval_s": None}, seed=0)


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("custom_reward_term_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def standing_state(base_pos: torch.Tensor) -> RobotState:
    """An upright robot at rest at ``base_pos`` (n, 3), float64."""
    n, z = base_pos.shape[0], lambda *shape: torch.zeros(*shape, dtype=torch.float64)
    upright = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * n, dtype=torch.float64)
    return RobotState.from_base(base_pos, upright, z(n, 3), z(n, 3), z(n, 12), z(n, 12), z(n, 12), z(n, 4, 3),
                                z(n, 4, 3), z(n, 9, 3))


def _context(state, extras):
    n = state.base_pos.shape[0]
    zeros, no_feet = torch.zeros(n, 12), torch.zeros(n, 4, dtype=torch.bool)
    return RewardContext(
        state=state, action=zeros, last_action=zeros, last_joint_vel=zeros, last_joint_torque=zeros, dt=go2.POLICY_DT,
        default_joint_pos=torch.zeros(12), is_flat=torch.ones(n, dtype=torch.bool), command_vel=torch.full((n,), 0.5),
        goal_pos=torch.zeros(n, 3), target_yaw=torch.zeros(n), contact_filtered=no_feet, feet_on_edge=no_feet,
        terrain_level=torch.zeros(n, dtype=torch.long), extras=extras)


def test_the_term_is_a_function_of_a_hand_built_context(example):
    state = standing_state(torch.tensor([[0.0, 0.0, 0.5], [0.0, 0.0, 0.2]], dtype=torch.float64))
    ctx = _context(state, {"ground_under_base": torch.tensor([0.1, 0.0], dtype=torch.float64)})
    torch.testing.assert_close(example.BASE_HEIGHT(ctx), torch.tensor([0.01, 0.01], dtype=torch.float64))
    with pytest.raises(KeyError, match="ground_under_base"):  # an input no term declared names itself
        example.base_height_error(_context(state, {}))


def _steps(env: ParkourEnv, steps: int = 12):
    generator = torch.Generator().manual_seed(0)
    td, outputs = env.reset(), []
    for _ in range(steps):
        td["action"] = 2 * torch.rand(env.num_envs, go2.NUM_JOINTS, generator=generator) - 1
        out, td = env.step_and_maybe_reset(td)
        ground = env.terrain.height_at(env.sim.qpos[:, :2].float()).double()
        outputs.append((out["next"].clone(), env.sim.qpos[:, 2] - ground))
    return outputs


def test_the_env_adds_the_term_to_its_reward_and_logs_it(example):
    custom, default = example.make_env(**SETTINGS), ParkourEnv(**SETTINGS)
    assert list(custom.reward_terms)[-1] == "base_height" and "base_height" not in default.reward_terms
    for (out, height), (base, _) in zip(_steps(custom), _steps(default)):
        term = out["reward_terms", "base_height"].squeeze(-1)
        expected = -2.0 * custom.dt * (height - 0.3).square()
        torch.testing.assert_close(term, expected.float(), rtol=1e-5, atol=1e-7)
        # the same seed and actions: the reward is the default one plus the new term
        torch.testing.assert_close(out["reward"], base["reward"] + out["reward_terms", "base_height"], rtol=1e-5, atol=1e-6)
        assert torch.equal(out["proprio", "joint_pos"], base["proprio", "joint_pos"])
    assert (term != 0).all()


def test_the_main_block_runs(example, capsys):
    example.main(num_envs=2, steps=3)
    assert "base_height" in capsys.readouterr().out
