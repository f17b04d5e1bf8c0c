"""The terrain curriculum of EP (``legged_robot.py``, ``_update_terrain_curriculum``): promote, demote, wrap past the top."""

from __future__ import annotations

import torch


class Curriculum:
    """Moves each environment between difficulty rows when it is reset.

    On reset an environment goes up a row when the distance it walked exceeds
    ``promote_distance_ratio * v_cmd * episode_length_s``, down a row when it is
    below ``demote_distance_ratio`` times that, and otherwise stays. One that
    goes past the top row is sent to a uniformly random row (EP), and the bottom
    row is a floor. Columns (terrain types) never change.

    Args:
        num_rows: difficulty rows of the grid.
        num_cols: columns of the grid.
        max_init_level: initial rows are drawn from ``{0, ..., max_init_level}``
            (clamped to the grid).
        promote_distance_ratio: fraction of the commanded distance above which
            an environment is promoted.
        demote_distance_ratio: fraction below which it is demoted.
        episode_length_s: episode length (s) that the commanded distance is
            computed over.

    Examples:
        >>> import torch
        >>> curriculum = Curriculum(10, 4)
        >>> g = torch.Generator().manual_seed(0)
        >>> rows, cols = curriculum.initial_levels(8, g)
        >>> cols.tolist()
        [0, 0, 1, 1, 2, 2, 3, 3]
        >>> curriculum.update(torch.tensor([3, 3, 3]), torch.tensor([15.0, 8.0, 1.0]),
        ...                   torch.tensor([0.8, 0.8, 0.8]), g).tolist()
        [4, 3, 2]
    """

    def __init__(
        self,
        num_rows: int,
        num_cols: int,
        max_init_level: int = 5,
        promote_distance_ratio: float = 0.8,
        demote_distance_ratio: float = 0.4,
        episode_length_s: float = 20.0,
    ):
        for name, value in (("num_rows", num_rows), ("num_cols", num_cols)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"Curriculum.{name} must be an integer >= 1, got {value!r}")
        if not isinstance(max_init_level, int) or max_init_level < 0:
            raise ValueError(f"Curriculum.max_init_level must be an integer >= 0, got {max_init_level!r}")
        if not 0 <= demote_distance_ratio <= promote_distance_ratio:
            raise ValueError(
                "Curriculum needs 0 <= demote_distance_ratio <= promote_distance_ratio, got"
                f" demote_distance_ratio={demote_distance_ratio}, promote_distance_ratio={promote_distance_ratio}"
            )
        if episode_length_s <= 0:
            raise ValueError(f"Curriculum.episode_length_s must be positive, got {episode_length_s}")
        self.num_rows = num_rows
        self.num_cols = num_cols
        self.max_init_level = max_init_level
        self.promote_distance_ratio = float(promote_distance_ratio)
        self.demote_distance_ratio = float(demote_distance_ratio)
        self.episode_length_s = float(episode_length_s)
        # running counts, for logging and for resuming
        self.num_promoted = 0
        self.num_demoted = 0
        self.num_wrapped = 0

    def initial_levels(
        self, num_envs: int, generator: torch.Generator | None = None, device: torch.device | str | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Initial rows ``u{0..max_init_level}`` and columns spread evenly (EP).

        Args:
            num_envs: number of environments.
            generator: draws the rows.
            device: of the result; by default the generator's (or the CPU).

        Returns:
            rows, cols: long tensors (num_envs,).
        """
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        top = min(self.max_init_level, self.num_rows - 1)
        draw_device = generator.device if generator is not None else (device or "cpu")
        device = draw_device if device is None else device
        rows = torch.randint(0, top + 1, (num_envs,), generator=generator, device=draw_device)
        # EP assigns contiguous blocks of environments to each column
        cols = torch.div(torch.arange(num_envs, device=rows.device) * self.num_cols, num_envs,
                         rounding_mode="floor")
        return rows.to(device), cols.to(device)

    def update(
        self,
        rows: torch.Tensor,
        distance: torch.Tensor,
        command_vel: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """New rows for environments being reset.

        Args:
            rows: (n,) current rows.
            distance: (n,) distance each walked from its spawn point (m).
            command_vel: (n,) commanded forward speed (m/s).
            generator: for the random row of environments past the top.

        Returns:
            (n,) new rows, long, on ``rows``' device.
        """
        if not (rows.shape == distance.shape == command_vel.shape):
            raise ValueError(
                f"rows {tuple(rows.shape)}, distance {tuple(distance.shape)} and command_vel"
                f" {tuple(command_vel.shape)} must have the same shape"
            )
        target = command_vel.abs() * self.episode_length_s
        promote = distance > self.promote_distance_ratio * target
        demote = (distance < self.demote_distance_ratio * target) & ~promote
        new = rows.long() + promote.long() - demote.long()
        wrapped = new >= self.num_rows
        if wrapped.any():
            random_rows = torch.randint(0, self.num_rows, new.shape, generator=generator,
                                        device=generator.device if generator is not None else new.device)
            new = torch.where(wrapped, random_rows.to(new.device), new)
        new = new.clamp_min(0)
        self.num_promoted += int(promote.sum())
        self.num_demoted += int((demote & (rows > 0)).sum())
        self.num_wrapped += int(wrapped.sum())
        return new

    def state_dict(self) -> dict:
        """Settings and running counts."""
        return {
            "num_rows": self.num_rows, "num_cols": self.num_cols, "max_init_level": self.max_init_level,
            "promote_distance_ratio": self.promote_distance_ratio,
            "demote_distance_ratio": self.demote_distance_ratio,
            "episode_length_s": self.episode_length_s, "num_promoted": self.num_promoted,
            "num_demoted": self.num_demoted, "num_wrapped": self.num_wrapped,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; the grid size must match."""
        for name in ("num_rows", "num_cols"):
            if state[name] != getattr(self, name):
                raise ValueError(f"state_dict {name}={state[name]} does not match this curriculum's {getattr(self, name)}")
        for name in ("max_init_level", "promote_distance_ratio", "demote_distance_ratio",
                     "episode_length_s", "num_promoted", "num_demoted", "num_wrapped"):
            setattr(self, name, type(getattr(self, name))(state[name]))

    def __repr__(self) -> str:
        return (f"Curriculum(num_rows={self.num_rows}, num_cols={self.num_cols}, max_init_level="
                f"{self.max_init_level}, promote={self.promote_distance_ratio}, demote="
                f"{self.demote_distance_ratio}, episode_length_s={self.episode_length_s})")


__all__ = ["Curriculum"]
