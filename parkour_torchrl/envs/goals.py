"""Goal tracking as EP's (``legged_robot.py``, ``LeggedRobot._update_goals``): 8 goals per tile, switched when reached.

A goal counts as reached while the base is within ``reach_radius`` (0.2 m) of it in
xy; after it has been reached for ``reach_delay_s`` (0.1 s) the next goal becomes
active. Once the last goal is passed the episode is truncated (see the env).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from parkour_torchrl.utils.config import non_negative_int, positive_int, positive_number, require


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


class GoalTracker:
    """The goal state of robots stepped without an env's episode state (the sim2sim runner), under one :class:`GoalRule`.

    Args:
        num_envs: number of robots.
        num_goals: goals per tile (8).
        reach_radius, reach_delay_steps: the :class:`GoalRule`.

    Examples:
        >>> import torch
        >>> tracker = GoalTracker(1, num_goals=2, reach_radius=0.2, reach_delay_steps=2)
        >>> tracker.reset(torch.tensor([0]), torch.tensor([[[1.0, 0, 0], [2.0, 0, 0]]]))
        >>> on_goal = torch.tensor([[1.0, 0.05, 0.3]])
        >>> [tracker.update(on_goal).tolist() for _ in range(3)], tracker.goal_index.tolist()
        ([[False], [False], [False]], [1])
    """

    def __init__(self, num_envs: int, num_goals: int = 8, reach_radius: float = 0.2, reach_delay_steps: int = 5,
                 *, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None):
        require("num_goals", num_goals, positive_int)
        self.rule = GoalRule(reach_radius, reach_delay_steps)
        self.num_goals = num_goals
        self.goals = torch.zeros(num_envs, num_goals, 3, dtype=dtype, device=device)
        self.goal_index = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.reach_timer = torch.zeros(num_envs, dtype=torch.long, device=device)

    def reset(self, env_ids: torch.Tensor, goals: torch.Tensor) -> None:
        """Start ``env_ids`` at their first goal, with their tile's ``goals`` (k, num_goals, 3)."""
        self.goals[env_ids] = goals.to(self.goals)
        self.goal_index[env_ids] = 0
        self.reach_timer[env_ids] = 0

    def current(self) -> torch.Tensor:
        """(n, 3) the active goal (the last one once all are passed)."""
        return goal_at(self.goals, self.goal_index)

    def next(self) -> torch.Tensor:
        """(n, 3) the goal after the active one (the last one at the end)."""
        return goal_at(self.goals, self.goal_index + 1)

    def update(self, base_pos: torch.Tensor) -> torch.Tensor:
        """Advance the goals after a policy step; returns (n,) bool, the robots that have just passed their last goal."""
        self.goal_index, self.reach_timer, finished = self.rule.advance(base_pos, self.goals, self.goal_index,
                                                                        self.reach_timer)
        return finished
