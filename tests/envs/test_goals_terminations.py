import math

import pytest
import torch

from parkour_torchrl.envs import terminations as T
from parkour_torchrl.envs.goals import GoalRule, GoalTracker, goal_at
from parkour_torchrl.errors import ConfigError


def _goals(n):
    return torch.stack([torch.tensor([[float(i), 0.0, 0.0] for i in range(8)])] * n)


def _advance(rule, pos, goals, steps):
    """``steps`` applications of ``rule`` from the first goal: the index, timer and finished flags of each."""
    index = torch.zeros(goals.shape[0], dtype=torch.long)
    timer = torch.zeros_like(index)
    finished = []
    for _ in range(steps):
        index, timer, done = rule.advance(pos, goals, index, timer)
        finished.append(done.tolist())
    return index, timer, finished


def test_goals_advance_only_after_delay_when_base_is_on_them():
    rule = GoalRule(reach_radius=0.2, reach_delay_steps=5)
    pos = torch.tensor([[0.1, 0.0, 0.3], [0.5, 0.0, 0.3]], dtype=torch.float64)  # env 1 is 0.5 m away
    assert _advance(rule, pos, _goals(2), 5)[0].tolist() == [0, 0]
    index, timer, _ = _advance(rule, pos, _goals(2), 6)
    assert index.tolist() == [1, 0] and timer.tolist() == [0, 0]
    assert goal_at(_goals(2), index)[0, 0].item() == 1.0 and goal_at(_goals(2), index + 1)[0, 0].item() == 2.0


def test_passing_last_goal_is_reported_once():
    rule = GoalRule(reach_radius=0.2, reach_delay_steps=0)
    goals = _goals(1)
    index, timer, finished = torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long), []
    for g in range(8):
        index, timer, done = rule.advance(torch.tensor([[float(g), 0.0, 0.3]], dtype=torch.float64), goals, index,
                                          timer)
        finished.append(bool(done[0]))
    assert finished == [False] * 7 + [True]
    assert index.tolist() == [8]
    assert goal_at(goals, index)[0, 0].item() == 7.0  # stays on the last goal


def test_the_tracker_of_the_sim2sim_runner_applies_its_rule():
    tracker = GoalTracker(2, reach_radius=0.2, reach_delay_steps=5)
    tracker.reset(torch.arange(2), _goals(2))
    pos = torch.tensor([[0.1, 0.0, 0.3], [0.5, 0.0, 0.3]], dtype=torch.float64)
    for _ in range(6):
        tracker.update(pos)
    assert tracker.rule == GoalRule(0.2, 5) and tracker.goal_index.tolist() == [1, 0]
    assert tracker.current()[0, 0].item() == 1.0 and tracker.next()[0, 0].item() == 2.0


def test_goal_rule_rejects_a_bad_radius():
    with pytest.raises(ValueError, match="goal_reach_radius"):
        GoalRule(reach_radius=0.0)


def test_the_env_reach_radius_lives_in_one_goal_rule():
    from parkour_torchrl.envs import ParkourEnv

    env = ParkourEnv(2, terrain={"num_rows": 2, "num_cols": 6}, goal_reach_radius=0.7, goal_reach_delay_s=0.06,
                     num_threads=1, seed=0)
    assert env.goal_rule == GoalRule(0.7, 3)
    assert env._step_math.config.goal_rule is env.goal_rule


def _ending(state, ground, episode_step=None, goals_passed=None):
    n = state.base_pos.shape[0]
    spawn = torch.zeros(n, 3, dtype=torch.float64)
    spawn[:, 2] = ground
    return T.TerminationContext(state, spawn, torch.zeros(n, dtype=torch.long) if episode_step is None else episode_step,
                                1000, torch.zeros(n, dtype=torch.bool) if goals_passed is None else goals_passed)


def test_upside_down_and_fallen_terminate_upright_does_not(make_state):
    quat = torch.tensor([
        [1.0, 0.0, 0.0, 0.0],  # upright
        [0.0, 1.0, 0.0, 0.0],  # upside down (roll pi)
        [math.cos(0.76), 0.0, math.sin(0.76), 0.0],  # pitch 1.52
        [1.0, 0.0, 0.0, 0.0],  # upright but fell in a gap
    ], dtype=torch.float64)
    pos = torch.tensor([[0, 0, 0.3], [0, 0, 0.3], [0, 0, 0.3], [0, 0, -0.4]], dtype=torch.float64)
    state = make_state(quat=quat, base_pos=pos)
    ctx = _ending(state, torch.zeros(4, dtype=torch.float64))
    failed, timed_out = T.termination_flags(ctx, tuple(T.EP_TERMINATION_TERMS.values()))
    assert failed.tolist() == [False, True, True, True] and not timed_out.any()
    assert T.roll_exceeded(ctx).tolist() == [False, True, False, False]
    assert T.pitch_exceeded(ctx).tolist() == [False, False, True, False]
    assert T.fell_below_terrain(_ending(state, torch.full((4,), -0.5, dtype=torch.float64))).tolist() == [False] * 4
    later = _ending(state, torch.zeros(4, dtype=torch.float64), episode_step=torch.tensor([999, 1000, 0, 0]),
                    goals_passed=torch.tensor([False, False, True, False]))
    assert T.time_out(later).tolist() == [False, True, False, False]
    _, timed_out = T.termination_flags(later, tuple(T.EP_TERMINATION_TERMS.values()))
    assert timed_out.tolist() == [False, True, True, False]  # the time-out or the last goal passed


def test_termination_terms_follow_their_limits_and_can_be_dropped_or_added(make_state):
    tilted = make_state(2, quat=torch.tensor([[math.cos(0.5), math.sin(0.5), 0.0, 0.0]] * 2, dtype=torch.float64))  # roll 1.0
    ctx = _ending(tilted, torch.zeros(2, dtype=torch.float64))
    strict = T.ep_termination_terms(max_roll=0.8)
    assert T.termination_flags(ctx, tuple(strict.values()))[0].all()
    assert not T.termination_flags(ctx, tuple(T.EP_TERMINATION_TERMS.values()))[0].any()
    terms = T.resolve_termination_terms({"roll_exceeded": None, "tilted": T.TerminationTerm(T.roll_exceeded, {"limit": 0.5})})
    assert list(terms)[-1] == "tilted" and "roll_exceeded" not in terms
    assert T.termination_flags(ctx, tuple(terms.values()))[0].all()
    with pytest.raises(ConfigError, match="terminations.roll_exceeded"):
        T.resolve_termination_terms({"roll_exceeded": 1.5})
    with pytest.raises(ConfigError, match="time_out must be a bool"):
        T.TerminationTerm(T.time_out, time_out=1)


def test_a_set_without_time_outs_never_truncates(make_state):
    ctx = _ending(make_state(2), torch.zeros(2, dtype=torch.float64), episode_step=torch.tensor([5000, 0]),
                  goals_passed=torch.tensor([True, False]))
    failures_only = T.resolve_termination_terms({"time_out": None, "all_goals_passed": None})
    failed, timed_out = T.termination_flags(ctx, tuple(failures_only.values()))
    assert failed.dtype == timed_out.dtype == torch.bool and not failed.any() and not timed_out.any()
    assert T.termination_flags(ctx, ())[1].shape == (2,)
