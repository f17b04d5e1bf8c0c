"""StepMath: the fused post-physics math equals the env's separate calls, eager and compiled."""

import math

import pytest
import torch

from parkour_torchrl import layout
from parkour_torchrl.envs import observations as O
from parkour_torchrl.envs import rewards as R
from parkour_torchrl.envs import terminations as T
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.goals import GoalRule, goal_at
from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.envs.step_math import StepMath, inductor_available
from parkour_torchrl.robots import go2

DT = go2.POLICY_DT
MAX_STEPS = 50
needs_inductor = pytest.mark.skipif(not inductor_available(), reason="CPU inductor needs a C++ compiler")


def _random_step(n: int, seed: int, dtype: torch.dtype = torch.float64):
    """A RobotState and the step inputs, random but in the ranges a step sees (some goals near the base)."""
    g = torch.Generator().manual_seed(seed)

    def r(*shape, scale=1.0):
        return (torch.randn(*shape, generator=g, dtype=torch.float64) * scale).to(dtype)

    quat = torch.nn.functional.normalize(r(n, 4) + torch.tensor([3.0, 0, 0, 0], dtype=dtype), dim=-1)
    quat[: n // 8] = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=dtype)  # upside down: failures
    base_pos = r(n, 3) + torch.tensor([0.0, 0.0, 0.3], dtype=dtype)
    state = RobotState.from_base(
        base_pos, quat, r(n, 3), r(n, 3), r(n, 12, scale=0.5), r(n, 12, scale=5.0), r(n, 12, scale=10.0),
        r(n, 4, 3), r(n, 4, 3, scale=20.0), r(n, 9, 3, scale=0.5))
    goals = r(n, 8, 3, scale=2.0)
    goal_index = torch.randint(0, 9, (n,), generator=g)
    goals[:, :, :2] = torch.where(torch.rand(n, 1, 1, generator=g) < 0.5, base_pos[:, None, :2] + 0.05, goals[:, :, :2])
    inputs = dict(
        action=r(n, 12, scale=2.0).float(), last_action=r(n, 12, scale=2.0).float(),
        last_joint_vel=r(n, 12, scale=5.0), last_joint_torque=r(n, 12, scale=10.0),
        last_contact=torch.rand(n, 4, generator=g) < 0.5, feet_air_time=r(n, 4).abs(),
        default_joint_pos=torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=dtype),
        is_flat=torch.rand(n, generator=g) < 0.5, command_vel=r(n).abs(),
        terrain_level=torch.randint(0, 10, (n,), generator=g), feet_on_edge=torch.rand(n, 4, generator=g) < 0.3,
        spawn=r(n, 3, scale=0.2), episode_step=torch.randint(MAX_STEPS - 3, MAX_STEPS + 3, (n,), generator=g),
        scan_heights=r(n, layout.SCANDOTS_DIM, scale=0.5),
    )
    inputs.update(goals=goals, goal_index=goal_index, reach_timer=torch.randint(0, 4, (n,), generator=g))
    fields = {name: inputs[name] for name in EpisodeState.__dataclass_fields__ if name in inputs}
    episode = EpisodeState(**fields, stepped=torch.ones(n, dtype=torch.bool), priv_phys=torch.zeros(n, 29),
                           tile_index=torch.zeros(n, dtype=torch.long), batch_size=[n])
    return state, episode, inputs


def _call(step_math, state, episode, inputs):
    """``step_math`` on ``episode`` with the step's other inputs out of ``inputs``."""
    return step_math(state, episode, **{k: inputs[k] for k in ("action", "default_joint_pos", "feet_on_edge")})


def _step_math(compile: bool = False, dtype: torch.dtype = torch.float64) -> StepMath:
    return StepMath(R.PAPER_REWARD_TERMS, True, DT, compile=compile, dtype=dtype, max_episode_steps=MAX_STEPS,
                    goal_rule=GoalRule(0.2, 2))


def _separate_calls(state, inputs):
    """The env's step path as separate calls, in its order (ParkourEnv._step and ResetObserver.observe)."""
    contact, filtered = O.foot_contact(state.foot_force, inputs["last_contact"])
    goals = inputs["goals"]
    goal_index, reach_timer, finished = GoalRule(0.2, 2).advance(state.base_pos, goals, inputs["goal_index"],
                                                                 inputs["reach_timer"])
    goal = goal_at(goals, goal_index)
    yaws = O.goal_yaws(state.base_pos, goal, goal_at(goals, goal_index + 1))
    ctx = R.RewardContext(
        state=state, action=inputs["action"], last_action=inputs["last_action"],
        last_joint_vel=inputs["last_joint_vel"], last_joint_torque=inputs["last_joint_torque"], dt=DT,
        default_joint_pos=inputs["default_joint_pos"], is_flat=inputs["is_flat"], command_vel=inputs["command_vel"],
        goal_pos=goal, target_yaw=yaws[0], contact_filtered=filtered, feet_on_edge=inputs["feet_on_edge"],
        terrain_level=inputs["terrain_level"])
    paper = tuple(R.PAPER_REWARD_TERMS.values())
    reward, terms = R.reward_matrix(ctx, paper, R.reward_coefficients(paper, DT), True)
    ending = T.TerminationContext(state, inputs["spawn"], inputs["episode_step"], MAX_STEPS, finished)
    failed = T.roll_exceeded(ending) | T.pitch_exceeded(ending) | T.fell_below_terrain(ending)
    timed_out = T.time_out(ending) | finished
    proprio = O.concat_proprio(O.proprio_components(state, inputs["command_vel"], inputs["default_joint_pos"],
                                                    inputs["action"], filtered))
    return dict(
        contact=contact, contact_filtered=filtered, goal_index=goal_index,
        reach_timer=reach_timer, finished=finished, target_yaw=yaws[0], next_target_yaw=yaws[1],
        reward=reward, reward_terms=terms, failed=failed, timed_out=timed_out, proprio=proprio,
        heading=O.heading(state.yaw, *yaws), scandots=O.scandots_from_heights(state.base_pos, inputs["scan_heights"]),
        priv_robot=O.priv_robot(state),
        episode_distance=(state.base_pos[:, :2] - inputs["spawn"][:, :2]).norm(dim=-1, keepdim=True),
        feet_air_time=inputs["feet_air_time"],  # the paper's terms leave the counter as it is
    )


def test_eager_step_math_equals_the_separate_calls_bitwise():
    state, episode, inputs = _random_step(64, seed=0)
    expected = _separate_calls(state, inputs)
    out = _call(_step_math(), state, episode, inputs)
    assert set(out._fields) == set(expected)
    for name, value in out._asdict().items():
        assert value.dtype == expected[name].dtype, name
        assert torch.equal(value, expected[name]), name
    # the episode state comes back carried forward: goals advanced, this step's as the last
    assert torch.equal(episode.goal_index, expected["goal_index"])
    assert torch.equal(episode.reach_timer, expected["reach_timer"])
    assert torch.equal(episode.last_contact, expected["contact"])
    assert episode.last_action is inputs["action"] and episode.last_joint_vel is state.joint_vel
    assert episode.last_joint_torque is state.joint_torque
    # the inputs cover every branch: failures, time-outs, goal switches, finishes
    assert out.failed.any() and not out.failed.all() and out.timed_out.any() and not out.timed_out.all()
    assert (out.goal_index != inputs["goal_index"]).any() and out.finished.any()


def test_padded_command_and_priv_robot_equal_the_column_writes(make_state):
    v = torch.tensor([0.3, -0.2, 1.1], dtype=torch.float64)
    old = v.new_zeros(3, 3)
    old[:, 2] = v
    assert torch.equal(O.command(v), old * layout.PROPRIO_SCALES["command"])
    state = make_state(3, lin_vel_world=torch.tensor([[1.0, -2.0, 0.5]] * 3, dtype=torch.float64))
    old = torch.zeros(3, layout.PRIV_ROBOT_DIM, dtype=torch.float64)
    old[:, :3] = state.base_lin_vel * layout.LIN_VEL_SCALE
    assert torch.equal(O.priv_robot(state), old)


def test_step_math_follows_the_input_dtype():
    state, episode, inputs = _random_step(16, seed=1, dtype=torch.float32)
    out = _call(_step_math(dtype=torch.float32), state, episode, inputs)
    for name in ("reward", "reward_terms", "proprio", "heading", "scandots", "priv_robot", "episode_distance"):
        assert getattr(out, name).dtype == torch.float32, name
    assert out.contact.dtype == out.failed.dtype == torch.bool and out.goal_index.dtype == torch.long


def test_bad_compile_flag_is_rejected():
    with pytest.raises(ValueError, match="compile"):
        StepMath(R.PAPER_REWARD_TERMS, True, DT, compile="yes")


@needs_inductor
@pytest.mark.slow  # inductor compiles the whole step: ~10-25 s on 2 cores
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_compiled_step_math_matches_eager_and_compiles_once(dtype):
    torch._dynamo.reset()
    compiled, eager = _step_math(compile=True, dtype=dtype), _step_math(dtype=dtype)
    tol = dict(rtol=1e-12, atol=1e-12) if dtype == torch.float64 else dict(rtol=1e-5, atol=1e-5)
    with torch._dynamo.config.patch(error_on_recompile=True):
        for seed in range(3):  # new values, same shapes: no recompile
            state, episode, inputs = _random_step(64, seed, dtype)
            _, eager_episode, _ = _random_step(64, seed, dtype)
            out = _call(compiled, state, episode, inputs)
            ref = _call(eager, state, eager_episode, inputs)
            for name, value in out._asdict().items():
                expected = getattr(ref, name)
                assert value.dtype == expected.dtype and value.shape == expected.shape, name
                if value.is_floating_point():
                    torch.testing.assert_close(value, expected, **tol, msg=name)
                else:
                    assert torch.equal(value, expected), name
            assert torch.equal(episode.goal_index, eager_episode.goal_index)


@needs_inductor
def test_compiled_reward_terms_match_eager_on_a_small_graph(make_state):
    # a fast check of the default suite that the terms trace without graph breaks
    state, _, inputs = _random_step(8, seed=2)
    ctx = R.RewardContext(
        state=state, action=inputs["action"], last_action=inputs["last_action"],
        last_joint_vel=inputs["last_joint_vel"], last_joint_torque=inputs["last_joint_torque"], dt=DT,
        default_joint_pos=inputs["default_joint_pos"], is_flat=inputs["is_flat"], command_vel=inputs["command_vel"],
        goal_pos=state.base_pos + 1.0, target_yaw=state.yaw + 0.5, contact_filtered=inputs["last_contact"],
        feet_on_edge=inputs["feet_on_edge"], terrain_level=inputs["terrain_level"])
    names = tuple(R.PAPER_REWARD_TERMS[k] for k in ("tracking_goal_vel", "collision", "feet_stumble", "feet_edge"))
    coefficients = R.reward_coefficients(names, DT)
    fn = torch.compile(R.reward_matrix, fullgraph=True, dynamic=False)
    total, terms = fn(ctx, names, coefficients, True)
    ref_total, ref_terms = R.reward_matrix(ctx, names, coefficients, True)
    torch.testing.assert_close(terms, ref_terms, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(total, ref_total, rtol=1e-12, atol=1e-12)
    assert math.isfinite(float(total.sum()))


@pytest.mark.slow
def test_parkour_env_with_compiled_step_math_matches_eager():
    from parkour_torchrl.envs import ParkourEnv

    kwargs = dict(num_envs=16, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0)
    outputs = []
    for compiled in (False, True):
        env = ParkourEnv(compile_step_math=compiled, **kwargs)
        td, generator, steps = env.reset(), torch.Generator().manual_seed(0), []
        for _ in range(30):
            td["action"] = 4 * (2 * torch.rand(16, 12, generator=generator) - 1)
            out, td = env.step_and_maybe_reset(td)
            steps.append(out["next"].clone())
        outputs.append(torch.stack(steps))
    eager, compiled = outputs
    for key in eager.keys(True, True):
        if eager[key].is_floating_point():
            torch.testing.assert_close(compiled[key], eager[key], rtol=1e-6, atol=1e-6, msg=lambda m: f"{key}: {m}")
        else:
            assert torch.equal(compiled[key], eager[key]), key


def test_parkour_env_compile_switches_the_step_math_not_the_whole_step():
    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.errors import ConfigError

    env = ParkourEnv(2, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0)
    assert not env.step_math_compiled
    assert env.compile() is env and env.step_math_compiled
    assert env.eager() is env and not env.step_math_compiled
    built = ParkourEnv(2, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0, compile=True)
    assert built.step_math_compiled  # TorchRL's constructor keyword reaches ParkourEnv.compile
    with pytest.raises(ConfigError, match="mode"):
        env.compile(mode="reduce-overhead")
