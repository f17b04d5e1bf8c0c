"""Where robots being reset start (EP ``legged_robot.py``: ``_reset_root_states``, ``_reset_dofs``) and the tile each simulation holds.

:class:`Spawner` draws the spawn pose and the joint positions of the robots a reset
places, writes them into the simulation, and decides once whether a reset needs ``mj_forward`` (only a robot that may
touch the ground at spawn does); :class:`TileSlots` rewrites a simulation's pool of
boxes when its env moves to another tile.
"""

from __future__ import annotations

import math

import mujoco
import torch

from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.sim.ops import index_as_slice, yaw_to_quat
from parkour_torchrl.terrain import TerrainGrid


class Spawner:
    """The start of an episode: spawn point and yaw on the env's tile, joint positions with EP's reset noise.

    Args:
        model: the compiled model (its joint ranges and foot geoms).
        indices: its :class:`~parkour_torchrl.robots.go2_model.Go2Indices`.
        terrain: the env's terrain (its tile origins and ground heights).
        reset_joint_noise: ``(low, high)`` added to the default joint positions (None: none).
        spawn_xy_range, spawn_yaw_range: uniform jitter of the spawn point (m) and yaw (rad).
        dtype, device: of the simulation state.

    Attributes:
        default_q: (12,) the default joint positions.
        joint_range: (12, 2) the joints' ranges (the reset clips to them).
    """

    def __init__(self, model: mujoco.MjModel, indices: Go2Indices, terrain: TerrainGrid, *,
                 reset_joint_noise: tuple[float, float] | None, spawn_xy_range: float, spawn_yaw_range: float,
                 dtype: torch.dtype, device: torch.device):
        self.model, self.indices, self.terrain = model, indices, terrain
        self.reset_joint_noise = reset_joint_noise
        self.spawn_xy_range, self.spawn_yaw_range = float(spawn_xy_range), float(spawn_yaw_range)
        self.default_q = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=dtype, device=device)
        joint_ids = [model.jnt_qposadr.tolist().index(int(a)) for a in indices.joint_qpos]
        self.joint_range = torch.as_tensor(model.jnt_range[joint_ids], dtype=dtype, device=device)
        # contiguous columns are written through a slice, in place (an index gathers and scatters)
        self._jnt_slice, self._act_slice = index_as_slice(indices.joint_qpos), index_as_slice(indices.actuators)
        self._jnt_idx = torch.as_tensor(indices.joint_qpos, dtype=torch.long, device=device)
        self._act_idx = torch.as_tensor(indices.actuators, dtype=torch.long, device=device)

    @property
    def deterministic(self) -> bool:
        """Every reset on a tile starts from the same pose (no spawn jitter)."""
        return self.spawn_xy_range == 0 and self.spawn_yaw_range == 0

    def pose(self, rows: torch.Tensor, cols: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """``(spawn (k, 3), yaw (k,))`` of robots placed on tiles ``(rows, cols)``, in the simulation's dtype and device."""
        # drawn on the CPU in float64 whatever the backend, so that a seed gives the same
        # episodes on every backend (up to its precision)
        k = rows.numel()
        spawn = self.terrain.origins[rows, cols].to(device="cpu", dtype=torch.float64)
        if self.spawn_xy_range > 0:
            spawn[:, :2] += (2 * torch.rand(k, 2, generator=generator, dtype=torch.float64) - 1) * self.spawn_xy_range
        yaw = (2 * torch.rand(k, generator=generator, dtype=torch.float64) - 1) * self.spawn_yaw_range
        return spawn.to(self.default_q), yaw.to(self.default_q)

    def joint_positions(self, k: int, generator: torch.Generator) -> torch.Tensor:
        """(k, 12) joint positions of robots being reset: the default pose plus EP's reset noise."""
        if self.reset_joint_noise is None:
            return self.default_q.expand(k, -1)
        low, high = self.reset_joint_noise
        noise = torch.rand(k, go2.NUM_JOINTS, generator=generator, dtype=torch.float64) * (high - low) + low
        return (self.default_q + noise.to(self.default_q)).clamp(self.joint_range[:, 0], self.joint_range[:, 1])

    def place(self, sim: SimBackend, ids: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor,
              generator: torch.Generator) -> torch.Tensor:
        """Writes the start of simulations ``ids`` on tiles ``(rows, cols)``; returns their spawn points ``(k, 3)``.

        The base at :data:`~parkour_torchrl.robots.go2.SPAWN_HEIGHT` above the spawn point
        (:meth:`pose`), the joints at :meth:`joint_positions`, the PD targets at the
        default pose. Called after ``sim.reset(ids)``, which zeroed the velocities.
        """
        spawn, yaw = self.pose(rows, cols, generator)
        i, qpos = self.indices, sim.qpos
        qpos[ids, i.base_qpos : i.base_qpos + 3] = spawn + torch.tensor([0.0, 0.0, go2.SPAWN_HEIGHT]).to(spawn)
        qpos[ids, i.base_qpos + 3 : i.base_qpos + 7] = yaw_to_quat(yaw)
        joints = self.joint_positions(ids.numel(), generator)
        if self._jnt_slice is not None:
            qpos[ids, self._jnt_slice] = joints
        else:
            qpos[ids[:, None], self._jnt_idx] = joints
        if self._act_slice is not None:
            sim.ctrl[ids, self._act_slice] = self.default_q
        else:
            sim.ctrl[ids[:, None], self._act_idx] = self.default_q
        return spawn

    def lowest_foot_below_base(self) -> float:
        """How far the lowest foot centre can sit below the base at spawn (m), over the reset joint noise.

        Each foot depends only on its leg's three joints, so a grid over the noise box
        (5 values a joint, clipped to the ranges as the reset clips them), all legs at
        once, bounds it: 125 kinematics passes of the bare model, at construction.
        """
        data = mujoco.MjData(self.model)
        base = self.indices.base_qpos
        data.qpos[base : base + 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        default_q = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
        joint_range = self.joint_range.to(device="cpu", dtype=torch.float64)
        if self.reset_joint_noise is None:
            grid = default_q[None, :]
        else:
            low, high = self.reset_joint_noise
            values = torch.linspace(low, high, 5, dtype=torch.float64)
            combos = torch.cartesian_prod(values, values, values)  # (125, 3): one (hip, thigh, calf) each
            grid = default_q + combos.repeat(1, go2.NUM_JOINTS // 3)  # joint order: leg-major, hip/thigh/calf
        grid = grid.clamp(joint_range[:, 0], joint_range[:, 1])
        feet = list(self.indices.foot_geoms)
        lowest = math.inf
        for q in grid.tolist():
            data.qpos[self.indices.joint_qpos] = q
            mujoco.mj_kinematics(self.model, data)
            lowest = min(lowest, float(data.geom_xpos[feet, 2].min()))
        return -lowest

    def touches_ground(self, margin: float = 0.02) -> bool:
        """Whether a robot spawned on any tile may touch the ground before its first step.

        A reset needs ``mj_forward`` only for the contact sensors: everything else the
        reset observation reads is the state just written. A robot spawned in the air
        has no contact, so its reset skips the forward (the next step recomputes every
        derived quantity). Here the lowest reach of the feet at spawn, over every
        joint position the reset noise can draw, is compared with the highest ground of
        every tile's spawn area.
        """
        radius = float(self.model.geom_size[list(self.indices.foot_geoms), 0].max())
        # The feet's lowest reach over the reset joint noise (the robots just placed show
        # one draw of it), under a base spawned go2.SPAWN_HEIGHT above the tile origin.
        clearance = go2.SPAWN_HEIGHT - self.lowest_foot_below_base() - radius
        half = 0.5 + self.spawn_xy_range  # the robot's footprint around the spawn point, and the jitter
        offsets = torch.linspace(-half, half, 11)
        square = torch.stack(torch.meshgrid(offsets, offsets, indexing="ij"), -1).reshape(-1, 2)
        origins = self.terrain.origins.reshape(-1, 3).float()
        ground = self.terrain.height_at(origins[:, None, :2] + square.to(origins.device))
        relief = float((ground - origins[:, None, 2]).max())
        return clearance <= relief + margin


class TileSlots:
    """The tile ``(row, col)`` each simulation's pool of boxes holds, rewritten when its env moves.

    Args:
        terrain: the env's terrain.
        sim: the simulator (its per-env pool geometry fields).
    """

    def __init__(self, terrain: TerrainGrid, sim: SimBackend):
        self.terrain, self.sim = terrain, sim
        self.tiles = torch.full((sim.num_envs, 2), -1, dtype=torch.long)  # none yet

    def write(self, env_ids: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> None:
        """Give simulations ``env_ids`` the pool geometry of tiles ``(rows, cols)`` (:meth:`TerrainGrid.write_tile_fields`)."""
        # an env reset on the tile it already holds keeps its geometry: most resets leave
        # the level as it was, and the writes cost ~0.2 ms a partial reset at 256 envs
        tiles = torch.stack((rows, cols), dim=1)
        moved = (self.tiles[env_ids] != tiles).any(dim=1)
        if not bool(moved.all()):
            env_ids, rows, cols, tiles = env_ids[moved], rows[moved], cols[moved], tiles[moved]
            if env_ids.numel() == 0:
                return
        self.tiles[env_ids] = tiles
        self.terrain.write_tile_fields(self.sim, env_ids, rows, cols)
