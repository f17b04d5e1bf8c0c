"""Goal tracking as EP's (``legged_robot.py``, ``LeggedRobot._update_goals``): 8 goals per tile, switched when reached.

A goal counts as reached while the base is within ``reach_radius`` (0.2 m) of it in
xy; after it has been reached for ``reach_delay_s`` (0.1 s) the next goal becomes
active. Once the last goal is passed the episode is truncated (see the env).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from parkour_torchrl.utils.config import non_negative_int, positive_number, require


def goal_at(goals: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(n, 3) goal ``index`` of each env (clamped to the last goal) out of ``goals`` (n, num_goals, 3).

    A gather rather than ``goals[arange(n), index]``: no row index to build or keep on
    the goals' device, and the same copy of the same values.
    """
    index = index.clamp(max=goals.shape[1] - 1)
    return goals.gather(1, index[:, None, None].expand(-1, 1, goals.shape[2]))[:, 0]


def advance_goals(base_pos: torch.Tensor, goals: torch.Tensor, goal_index: torch.Tensor, reach_timer: torch.Tensor,
                  reach_radius: float, reach_delay_steps: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One policy step of goal switching, as a pure function (:meth:`GoalRule.advance` applies it).

    Args:
        base_pos: (n, 3) base position after the step.
        goals: (n, num_goals, 3).
        goal_index: (n,) long, the active goal.
        reach_timer: (n,) long, steps the active goal has been reached.
        reach_radius: xy distance that counts as reaching a goal (m).
        reach_delay_steps: steps a goal must stay reached before switching.

    Returns:
        ``(goal_index, reach_timer, finished)``: the new index and timer (new tensors)
        and (n,) bool, the envs that have just passed their last goal.
    """
    current = goal_at(goals, goal_index)
    reached = (base_pos[:, :2] - current[:, :2].to(base_pos.dtype)).norm(dim=-1) < reach_radius
    reach_timer = reach_timer + reached.long()
    switch = reach_timer > reach_delay_steps
    goal_index = goal_index + switch.long()
    # masked_fill, not timer[switch] = 0: no nonzero() of the mask (a host sync on GPU)
    reach_timer = reach_timer.masked_fill(switch, 0)
    return goal_index, reach_timer, switch & (goal_index >= goals.shape[1])


@dataclass(frozen=True)
class GoalRule:
    """When a goal counts as reached and the next one activates: the one place of the reach radius.

    The per-env goal state (the tile's goals, the active index, the reach timer) is the
    env's :class:`~parkour_torchrl.envs.episode.EpisodeState`; the rule is its constants
    (Python numbers: the compiled step math bakes them into its graph).

    Args:
        reach_radius: xy distance that counts as reaching a goal (m).
        reach_delay_steps: policy steps a goal must stay reached before switching.

    Examples:
        >>> import torch
        >>> rule = GoalRule(reach_radius=0.2, reach_delay_steps=2)
        >>> goals = torch.tensor([[[1.0, 0, 0], [2.0, 0, 0]]])
        >>> index, timer = torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long)
        >>> on_goal = torch.tensor([[1.0, 0.05, 0.3]])
        >>> for _ in range(3):
        ...     index, timer, finished = rule.advance(on_goal, goals, index, timer)
        >>> index.tolist(), timer.tolist(), finished.tolist()
        ([1], [0], [False])
    """

    reach_radius: float = 0.2
    reach_delay_steps: int = 5

    def __post_init__(self):
        require("goal_reach_radius", self.reach_radius, positive_number)
        require("reach_delay_steps", self.reach_delay_steps, non_negative_int)

    def advance(self, base_pos: torch.Tensor, goals: torch.Tensor, goal_index: torch.Tensor,
                reach_timer: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:func:`advance_goals` under this rule: ``(goal_index, reach_timer, finished)``."""
        return advance_goals(base_pos, goals, goal_index, reach_timer, self.reach_radius, self.reach_delay_steps)
