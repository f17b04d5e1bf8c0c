"""The per-env episode state: what a :class:`~parkour_torchrl.envs.parkour_env.ParkourEnv` remembers between steps.

One :class:`EpisodeState` (a ``tensorclass``, batch ``[num_envs]``) holds every per-env
buffer the step reads and writes besides the simulator's own state, as MuJoCo
Playground's ``State.info`` does: the step hands it to the step math
(:class:`~parkour_torchrl.envs.step_math.StepMath`), which reads it and carries it
forward; resets write the rows of the envs they place (:meth:`EpisodeState.start`);
event terms (:mod:`.events`) change it between.
"""

from __future__ import annotations

import torch
from tensordict import tensorclass

from parkour_torchrl import layout
from parkour_torchrl.robots import go2


@tensorclass
class EpisodeState:
    """Per-env buffers of the episodes under way, batched over ``n`` envs (the simulator's device).

    Attributes:
        last_action: (n, 12) float32, the previous step's clipped action (the one applied
            with ``action_delay``).
        last_joint_vel, last_joint_torque: (n, 12) one policy step earlier.
        last_contact: (n, 4) bool, the previous step's raw foot contact.
        feet_air_time: (n, 4) seconds each foot has been off the ground (filtered contact),
            what the ``feet_air_time`` reward term reads; the step math advances it only
            while that term is on, else it stays 0.
        episode_step: (n,) long, steps of the episode so far.
        stepped: (n,) bool, stepped since placed (the curriculum may judge the env).
        command_vel: (n,) forward-velocity command.
        spawn: (n, 3) spawn point (its z is the tile's ground origin).
        scan_heights: (n, 132) ground under the scandots, at the last refresh.
        priv_phys: (n, 29) float32, the randomised physics as observed (centred).
        is_flat: (n,) bool, the env's tile is a flat one.
        terrain_level: (n,) long, the env's terrain row.
        tile_index: (n,) long, ``row * num_cols + col`` of its tile.
        goals: (n, num_goals, 3) its tile's goals; ``goal_index``, ``reach_timer``: (n,)
            long, the active goal and the steps it has been reached.

    Examples:
        >>> state = EpisodeState.zeros(4, num_goals=8, dtype=torch.float64)
        >>> state.episode_step += 3
        >>> state.start(torch.tensor([1, 2]))
        >>> state.episode_step.tolist(), tuple(state.goals.shape)
        ([3, 0, 0, 3], (4, 8, 3))
    """

    last_action: torch.Tensor
    last_joint_vel: torch.Tensor
    last_joint_torque: torch.Tensor
    last_contact: torch.Tensor
    feet_air_time: torch.Tensor
    episode_step: torch.Tensor
    stepped: torch.Tensor
    command_vel: torch.Tensor
    spawn: torch.Tensor
    scan_heights: torch.Tensor
    priv_phys: torch.Tensor
    is_flat: torch.Tensor
    terrain_level: torch.Tensor
    tile_index: torch.Tensor
    goals: torch.Tensor
    goal_index: torch.Tensor
    reach_timer: torch.Tensor

    #: The fields an episode starts from zero (:meth:`start`).
    PER_EPISODE = ("last_action", "last_joint_vel", "last_joint_torque", "last_contact", "feet_air_time",
                   "episode_step", "stepped", "goal_index", "reach_timer")

    @classmethod
    def zeros(cls, num_envs: int, num_goals: int, dtype: torch.dtype = torch.float64,
              device: torch.device | str | None = None) -> "EpisodeState":
        """All-zero buffers for ``num_envs`` envs: ``dtype`` for the state-derived ones, float32 for the action's."""
        n, j = num_envs, go2.NUM_JOINTS

        def zeros(*shape, dtype=dtype):
            return torch.zeros(n, *shape, dtype=dtype, device=device)

        long, flag = torch.long, torch.bool
        return cls(
            last_action=zeros(j, dtype=torch.float32), last_joint_vel=zeros(j), last_joint_torque=zeros(j),
            last_contact=zeros(4, dtype=flag), feet_air_time=zeros(4), episode_step=zeros(dtype=long), stepped=zeros(dtype=flag),
            command_vel=zeros(), spawn=zeros(3), scan_heights=zeros(layout.SCANDOTS_DIM),
            priv_phys=zeros(layout.PRIV_PHYS_DIM, dtype=torch.float32), is_flat=zeros(dtype=flag),
            terrain_level=zeros(dtype=long), tile_index=zeros(dtype=long), goals=zeros(num_goals, 3),
            goal_index=zeros(dtype=long), reach_timer=zeros(dtype=long), batch_size=[n], device=device)

    def start(self, env_ids: torch.Tensor) -> None:
        """Zero the per-episode memory of ``env_ids`` (:data:`PER_EPISODE`): new episodes begin there."""
        for name in self.PER_EPISODE:
            # index_fill_: a scalar written through x[ids] = 0 goes through index_put_'s
            # broadcasting path, about twice the cost
            getattr(self, name).index_fill_(0, env_ids, 0)
