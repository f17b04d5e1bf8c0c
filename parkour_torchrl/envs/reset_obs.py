"""The observation rows a ``ParkourEnv`` reset hands out: the robots it just placed, as packed rows.

A row is computed from the simulation state (:func:`~parkour_torchrl.envs.observations.placed_observation`),
or, when every reset on a tile starts from the same state, taken from the tile's cached
row and patched with what differs between envs (command, joint noise, physics
parameters; :class:`~parkour_torchrl.envs.packed_obs.TileResetCache`). Without a forward
at reset (a robot spawned in the air) the sensors still hold the previous episode's
values, so the contact is read as none and the derived state is left unread.
"""

from __future__ import annotations

from functools import partial

import torch

from parkour_torchrl import layout
from parkour_torchrl.envs import observations as obs_fns
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.packed_obs import PackedLayout, TileResetCache
from parkour_torchrl.envs.spawn import Spawner
from parkour_torchrl.envs.state import StateReader
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.terrain import TerrainGrid

__all__ = ["ResetObserver"]


class ResetObserver:
    """Packed observation rows (:class:`~parkour_torchrl.envs.packed_obs.PackedLayout`) of robots just placed.

    Args:
        packed: the env's observation layout.
        reader: reads the robot state from ``sim``.
        sim, indices: the simulator and its Go2 indices.
        episode: the env's per-env state (its scan heights are written here).
        spawner: the env's spawner (its default joint positions and reset noise).
        terrain: the env's terrain (the ground under the scandots).
        scan_offsets: the scandots' offsets (:func:`~parkour_torchrl.envs.observations.scandot_offsets`).
    """

    def __init__(self, packed: PackedLayout, reader: StateReader, sim: SimBackend, indices: Go2Indices,
                 episode: EpisodeState, spawner: Spawner, terrain: TerrainGrid, scan_offsets: torch.Tensor):
        self.packed, self.reader, self.sim, self.indices = packed, reader, sim, indices
        self.episode, self.spawner, self.terrain, self.scan_offsets = episode, spawner, terrain, scan_offsets

    def observe(self, env_ids: torch.Tensor | None, *, state=None, contact=None) -> torch.Tensor:
        """Rows of ``env_ids`` (None: all) from the simulation state; ``state`` and ``contact``: read already (None reads them)."""
        if state is None:
            state = self.reader.read(self.sim, env_ids)
        sel = slice(None) if env_ids is None else env_ids
        parts, heights = obs_fns.placed_observation(state, self.episode, sel, self.spawner.default_q,
                                                    self.scan_offsets, self.terrain.height_at, contact)
        self.episode.scan_heights[sel] = heights
        return self.packed.pack(**parts, device=self.sim.device)

    def fresh(self, env_ids: torch.Tensor, forwarded: bool) -> torch.Tensor:
        """Rows of ``env_ids`` computed from the simulation state (``forwarded``: the reset ran a forward)."""
        everyone = env_ids.numel() == self.sim.num_envs
        if forwarded:
            return self.observe(None if everyone else env_ids)
        # see Spawner.touches_ground: without the forward the contact sensors are stale
        state = self.reader.read(self.sim, None if everyone else env_ids, derived=False)
        contact = self.episode.last_contact.new_zeros(env_ids.numel(), 4)
        return self.observe(None if everyone else env_ids, state=state, contact=contact)

    def placed(self, env_ids: torch.Tensor, cache: TileResetCache | None, forwarded: bool) -> torch.Tensor:
        """Rows of ``env_ids`` right after a reset placed them: from ``cache`` when there is one and no forward ran."""
        if cache is None or forwarded:
            return self.fresh(env_ids, forwarded)
        episode = self.episode
        rows = cache.lookup(episode.tile_index[env_ids], env_ids, partial(self.fresh, forwarded=False),
                            episode.scan_heights)
        command = obs_fns.command(episode.command_vel[env_ids]).to(rows.dtype)
        for columns in self.packed.command_columns:
            rows[:, columns] = command
        if self.spawner.reset_joint_noise is not None:
            joint_pos = self.sim.qpos[env_ids][:, self.indices.joint_qpos] - self.spawner.default_q
            joint_pos = (joint_pos * layout.PROPRIO_SCALES["joint_pos"]).to(rows.dtype)
            for columns in self.packed.joint_pos_columns:
                rows[:, columns] = joint_pos
        rows[:, self.packed.slices[(layout.PRIV_PHYS_KEY,)]] = episode.priv_phys[env_ids]
        return rows
