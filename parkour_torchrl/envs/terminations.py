"""Termination conditions (SPEC section 1), each a small function returning (n,) bool."""

from __future__ import annotations

import torch

from parkour_torchrl.envs.state import RobotState

MAX_ROLL: float = 1.5
MAX_PITCH: float = 1.5
MIN_BASE_HEIGHT: float = -0.25  # m, relative to the tile's ground origin


def roll_exceeded(state: RobotState, limit: float = MAX_ROLL) -> torch.Tensor:
    """|roll| > limit."""
    return state.roll.abs() > limit


def pitch_exceeded(state: RobotState, limit: float = MAX_PITCH) -> torch.Tensor:
    """|pitch| > limit."""
    return state.pitch.abs() > limit


def fell_below_terrain(state: RobotState, ground_z: torch.Tensor, margin: float = MIN_BASE_HEIGHT) -> torch.Tensor:
    """The base is more than ``-margin`` below the tile's ground origin (fell into a gap or off).

    Examples:
        >>> import torch
        >>> from types import SimpleNamespace
        >>> s = SimpleNamespace(base_pos=torch.tensor([[0.0, 0.0, 0.3], [0.0, 0.0, -0.3]]))
        >>> fell_below_terrain(s, torch.zeros(2)).tolist()
        [False, True]
    """
    return state.base_pos[:, 2] - ground_z < margin


def time_out(episode_step: torch.Tensor, max_steps: int) -> torch.Tensor:
    """The episode has run ``max_steps`` policy steps (a truncation)."""
    return episode_step >= max_steps


def failure(state: RobotState, ground_z: torch.Tensor, max_roll: float = MAX_ROLL, max_pitch: float = MAX_PITCH,
            min_height: float = MIN_BASE_HEIGHT) -> torch.Tensor:
    """roll, pitch or height termination (a failure, not a truncation).

    Examples:
        >>> import math, torch
        >>> from parkour_torchrl.envs.state import RobotState
        >>> upside_down = torch.tensor([[0.0, 1.0, 0.0, 0.0]])  # 180 deg about x
        >>> s = RobotState.from_base(torch.tensor([[0, 0, 0.3]]), upside_down, torch.zeros(1, 3), torch.zeros(1, 3),
        ...     torch.zeros(1, 12), torch.zeros(1, 12), torch.zeros(1, 12), torch.zeros(1, 4, 3),
        ...     torch.zeros(1, 4, 3), torch.zeros(1, 9, 3))
        >>> failure(s, torch.zeros(1)).tolist()
        [True]
    """
    return roll_exceeded(state, max_roll) | pitch_exceeded(state, max_pitch) | fell_below_terrain(state, ground_z, min_height)
