import math

import torch

from parkour_torchrl.envs import terminations as T
from parkour_torchrl.envs.goals import GoalTracker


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


def test_upside_down_and_fallen_terminate_upright_does_not(make_state):
    quat = torch.tensor([
        [1.0, 0.0, 0.0, 0.0],  # upright
        [0.0, 1.0, 0.0, 0.0],  # upside down (roll pi)
        [math.cos(0.76), 0.0, math.sin(0.76), 0.0],  # pitch 1.52
        [1.0, 0.0, 0.0, 0.0],  # upright but fell in a gap
    ], dtype=torch.float64)
    pos = torch.tensor([[0, 0, 0.3], [0, 0, 0.3], [0, 0, 0.3], [0, 0, -0.4]], dtype=torch.float64)
    state = make_state(quat=quat, base_pos=pos)
    ground = torch.zeros(4, dtype=torch.float64)
    assert T.failure(state, ground).tolist() == [False, True, True, True]
    assert T.roll_exceeded(state).tolist() == [False, True, False, False]
    assert T.pitch_exceeded(state).tolist() == [False, False, True, False]
    assert T.fell_below_terrain(state, ground - 0.5).tolist() == [False, False, False, False]
    assert T.time_out(torch.tensor([999, 1000]), 1000).tolist() == [False, True]
