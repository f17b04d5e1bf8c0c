import math

import pytest
import torch

from parkour_torchrl.envs import terminations as T
from parkour_torchrl.envs.goals import GoalTracker
from parkour_torchrl.errors import ConfigError


def _goals(n):
    return torch.stack([torch.tensor([[float(i), 0.0, 0.0] for i in range(8)])] * n)


def test_goals_advance_only_after_delay_when_base_is_on_them():
    tracker = GoalTracker(2, reach_radius=0.2, reach_delay_steps=5)
    tracker.reset(torch.arange(2), _goals(2))
    pos = torch.tensor([[0.1, 0.0, 0.3], [0.5, 0.0, 0.3]], dtype=torch.float64)  # env 1 is 0.5 m away
    for _ in range(5):
        tracker.update(pos)
    assert tracker.goal_index.tolist() == [0, 0]
    tracker.update(pos)
    assert tracker.goal_index.tolist() == [1, 0]
    assert tracker.current()[0, 0].item() == 1.0 and tracker.next()[0, 0].item() == 2.0


def test_passing_last_goal_is_reported_once():
    tracker = GoalTracker(1, reach_radius=0.2, reach_delay_steps=0)
    tracker.reset(torch.arange(1), _goals(1))
    finished = []
    for g in range(8):
        finished.append(bool(tracker.update(torch.tensor([[float(g), 0.0, 0.3]], dtype=torch.float64))[0]))
    assert finished == [False] * 7 + [True]
    assert tracker.finished().tolist() == [True]
    assert tracker.current()[0, 0].item() == 7.0  # stays on the last goal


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
