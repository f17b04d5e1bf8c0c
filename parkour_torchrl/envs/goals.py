"""Goal tracking of SPEC section 7: 8 goals per tile, switched when reached.

A goal counts as reached while the base is within ``reach_radius`` (0.2 m) of it in
xy; after it has been reached for ``reach_delay_s`` (0.1 s) the next goal becomes
active. Once the last goal is passed the episode is truncated (see the env).
"""

from __future__ import annotations

import torch


class GoalTracker:
    """Per-environment goal index and reach timer, batched.

    Args:
        num_envs: number of environments.
        num_goals: goals per tile (8).
        reach_radius: xy distance that counts as reaching a goal (m).
        reach_delay_steps: policy steps a goal must stay reached before switching.

    Examples:
        >>> import torch
        >>> tracker = GoalTracker(1, num_goals=2, reach_radius=0.2, reach_delay_steps=2)
        >>> goals = torch.tensor([[[1.0, 0, 0], [2.0, 0, 0]]])
        >>> tracker.reset(torch.tensor([0]), goals)
        >>> on_goal = torch.tensor([[1.0, 0.05, 0.3]])
        >>> [tracker.update(on_goal).tolist() for _ in range(3)], tracker.goal_index.tolist()
        ([[False], [False], [False]], [1])
    """

    def __init__(self, num_envs: int, num_goals: int = 8, reach_radius: float = 0.2, reach_delay_steps: int = 5):
        if num_goals < 1:
            raise ValueError(f"num_goals must be >= 1, got {num_goals}")
        if reach_radius <= 0:
            raise ValueError(f"goal_reach_radius must be > 0, got {reach_radius}")
        if reach_delay_steps < 0:
            raise ValueError(f"reach_delay_steps must be >= 0, got {reach_delay_steps}")
        self.num_goals = num_goals
        self.reach_radius = reach_radius
        self.reach_delay_steps = reach_delay_steps
        self.goals = torch.zeros(num_envs, num_goals, 3, dtype=torch.float64)
        self.goal_index = torch.zeros(num_envs, dtype=torch.long)
        self.reach_timer = torch.zeros(num_envs, dtype=torch.long)
        self._rows = torch.arange(num_envs)

    def reset(self, env_ids: torch.Tensor, goals: torch.Tensor) -> None:
        """Start ``env_ids`` at their first goal, with their tile's ``goals`` (k, num_goals, 3)."""
        self.goals[env_ids] = goals.to(self.goals.dtype)
        self.goal_index[env_ids] = 0
        self.reach_timer[env_ids] = 0

    def current(self) -> torch.Tensor:
        """(n, 3) the active goal (the last one once all are passed)."""
        return self.goals[self._rows, self.goal_index.clamp(max=self.num_goals - 1)]

    def next(self) -> torch.Tensor:
        """(n, 3) the goal after the active one (the last one at the end)."""
        return self.goals[self._rows, (self.goal_index + 1).clamp(max=self.num_goals - 1)]

    def update(self, base_pos: torch.Tensor) -> torch.Tensor:
        """Advance the goals after a policy step.

        Returns:
            (n,) bool: environments that have just passed their last goal.
        """
        reached = (base_pos[:, :2] - self.current()[:, :2].to(base_pos.dtype)).norm(dim=-1) < self.reach_radius
        self.reach_timer += reached.long()
        switch = self.reach_timer > self.reach_delay_steps
        self.goal_index += switch.long()
        self.reach_timer[switch] = 0
        return switch & (self.goal_index >= self.num_goals)

    def finished(self) -> torch.Tensor:
        """(n,) bool, every goal has been passed."""
        return self.goal_index >= self.num_goals
