"""The tile each env of a ``ParkourEnv`` stands on, and the terrain curriculum that moves it at a reset.

A tile is a row (difficulty level) and a column (terrain type) of the grid. At a reset an
env that walked is promoted or demoted by the :class:`~parkour_torchrl.terrain.Curriculum`
(EP ``legged_robot.py``: ``_update_terrain_curriculum``) on the distance from its spawn
point; columns never change. :class:`TerrainLevels` holds the levels on the CPU, where
the curriculum's and the tiles' bookkeeping runs, and saves them with the curriculum's
counters for a resume.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain import Curriculum

__all__ = ["TerrainLevels"]


class TerrainLevels:
    """Each env's terrain row and column, drawn by ``curriculum`` and moved by it at resets.

    Args:
        curriculum: the curriculum (its initial levels and its promotion rule).
        num_envs: number of envs.
        generator: the draw of the initial levels.

    Attributes:
        rows, cols: ``(num_envs,)`` long, on the CPU: the row (level) and column (type) of each env.
        drawn: whether the levels are still the initial draw (not loaded from a state).

    Examples:
        >>> levels = TerrainLevels(Curriculum(4, 2), 4, torch.Generator().manual_seed(0))
        >>> levels.cols.tolist()
        [0, 0, 1, 1]
        >>> state = levels.state_dict()
        >>> levels.load_state_dict({**state, "rows": torch.tensor([3, 2, 1, 0])})
        >>> levels.rows.tolist(), levels.drawn
        ([3, 2, 1, 0], False)
    """

    def __init__(self, curriculum: Curriculum, num_envs: int, generator: torch.Generator):
        self.curriculum, self.num_envs = curriculum, num_envs
        rows, cols = curriculum.initial_levels(num_envs, generator)
        self.rows, self.cols = rows.long(), cols.long()
        self.drawn = True

    def redraw(self, seed: int) -> None:
        """The initial levels drawn again, as the constructor draws them from a generator seeded with ``seed``."""
        rows, cols = self.curriculum.initial_levels(self.num_envs, torch.Generator().manual_seed(seed))
        self.rows, self.cols = rows.long(), cols.long()

    def update(self, env_ids: torch.Tensor, ids: torch.Tensor, episode: EpisodeState, qpos: torch.Tensor,
               generator: torch.Generator) -> None:
        """Promote or demote the envs ``env_ids`` being reset (``ids``: the same, where the simulation lives).

        An env reset before it took a step keeps its level; the distance is the base's
        from the episode's spawn point (``qpos``'s first two columns), NaN read as 0.
        """
        walked = episode.stepped[ids].cpu()
        if not walked.any():
            return
        moved = env_ids[walked]
        on_sim = ids[walked.to(ids.device)]
        distance = torch.nan_to_num((qpos[on_sim, :2] - episode.spawn[on_sim, :2]).norm(dim=-1), nan=0.0)
        self.rows[moved] = self.curriculum.update(self.rows[moved], distance.float().cpu(),
                                                  episode.command_vel[on_sim].float().cpu(), generator)

    def state_dict(self) -> dict:
        """The levels and the curriculum's counters."""
        return {"rows": self.rows.clone(), "cols": self.cols.clone(), "curriculum": self.curriculum.state_dict()}

    def load_state_dict(self, state: Mapping) -> None:
        """Restore :meth:`state_dict` (the grid: the curriculum's rows and columns).

        Raises:
            ConfigError: the state holds another number of envs, or levels outside the grid.
            ValueError: the curriculum's grid size differs (``Curriculum.load_state_dict``).
        """
        rows, cols = torch.as_tensor(state["rows"]).long(), torch.as_tensor(state["cols"]).long()
        if rows.shape != (self.num_envs,) or cols.shape != (self.num_envs,):
            raise ConfigError(f"curriculum state holds {tuple(rows.shape)} levels; this env has num_envs={self.num_envs}")
        self.curriculum.load_state_dict(state["curriculum"])
        if rows.max() >= self.curriculum.num_rows or cols.max() >= self.curriculum.num_cols:
            raise ConfigError("curriculum state levels lie outside this env's terrain grid")
        self.rows, self.cols = rows.clone(), cols.clone()
        self.drawn = False
