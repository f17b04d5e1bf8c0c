"""The robot's state as batched torch tensors, read from a :class:`~parkour_torchrl.sim.SimBackend`.

Everything downstream (observations, rewards, terminations) is a function of a
:class:`RobotState`, so it runs unchanged on any backend and can be unit-tested on
hand-built states. The quaternion and index math it uses is :mod:`parkour_torchrl.sim.ops`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.sim.ops import index_as_slice, quat_to_matrix, take


@dataclass
class RobotState:
    """Batched state of the Go2s, float64, leading dim ``num_envs``.

    Attributes:
        base_pos: (n, 3) world position of the base.
        base_quat: (n, 4) base orientation (w, x, y, z).
        base_lin_vel_world: (n, 3) base linear velocity, world frame.
        base_lin_vel: (n, 3) base linear velocity, base frame.
        base_ang_vel: (n, 3) base angular velocity, base frame.
        projected_gravity: (n, 3) unit gravity direction in the base frame.
        roll, pitch, yaw: (n,) base Euler angles.
        joint_pos, joint_vel, joint_torque: (n, 12) in ``go2.JOINT_NAMES`` order.
        foot_pos: (n, 4, 3) world position of each foot (``go2.LEGS`` order).
        foot_force: (n, 4, 3) net contact force on each foot, world frame.
        collision_force: (n, 9, 3) net contact force on each ``go2.COLLISION_BODIES`` body.
    """

    base_pos: torch.Tensor
    base_quat: torch.Tensor
    base_lin_vel_world: torch.Tensor
    base_lin_vel: torch.Tensor
    base_ang_vel: torch.Tensor
    projected_gravity: torch.Tensor
    roll: torch.Tensor
    pitch: torch.Tensor
    yaw: torch.Tensor
    joint_pos: torch.Tensor
    joint_vel: torch.Tensor
    joint_torque: torch.Tensor
    foot_pos: torch.Tensor
    foot_force: torch.Tensor
    collision_force: torch.Tensor

    @classmethod
    def from_base(cls, base_pos: torch.Tensor, base_quat: torch.Tensor, base_lin_vel_world: torch.Tensor,
                  base_ang_vel: torch.Tensor, joint_pos: torch.Tensor, joint_vel: torch.Tensor,
                  joint_torque: torch.Tensor, foot_pos: torch.Tensor, foot_force: torch.Tensor,
                  collision_force: torch.Tensor) -> "RobotState":
        """Build a state from the primary quantities, deriving the frames and angles.

        Examples:
            >>> import torch
            >>> n = 2
            >>> s = RobotState.from_base(torch.zeros(n, 3), torch.tensor([[1.0, 0, 0, 0]] * n),
            ...     torch.tensor([[1.0, 0, 0]] * n), torch.zeros(n, 3), torch.zeros(n, 12), torch.zeros(n, 12),
            ...     torch.zeros(n, 12), torch.zeros(n, 4, 3), torch.zeros(n, 4, 3), torch.zeros(n, 9, 3))
            >>> s.projected_gravity[0].abs().tolist(), s.base_lin_vel[0].tolist()
            ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
        """
        rot = quat_to_matrix(base_quat)  # world <- base
        # ZYX Euler angles from the matrix (the same angles as quat_to_rpy).
        roll = torch.atan2(rot[:, 2, 1], rot[:, 2, 2])
        pitch = torch.asin((-rot[:, 2, 0]).clamp(-1.0, 1.0))
        yaw = torch.atan2(rot[:, 1, 0], rot[:, 0, 0])
        return cls(
            base_pos=base_pos, base_quat=base_quat, base_lin_vel_world=base_lin_vel_world,
            # v_base = R^T v_world, as a row vector times R
            base_lin_vel=torch.bmm(base_lin_vel_world[:, None, :], rot)[:, 0], base_ang_vel=base_ang_vel,
            projected_gravity=-rot[:, 2, :], roll=roll, pitch=pitch, yaw=yaw,
            joint_pos=joint_pos, joint_vel=joint_vel, joint_torque=joint_torque, foot_pos=foot_pos,
            foot_force=foot_force, collision_force=collision_force,
        )

    def index(self, env_ids: torch.Tensor) -> "RobotState":
        """The states of a subset of environments."""
        return RobotState(**{f.name: getattr(self, f.name)[env_ids] for f in fields(self)})


class StateReader:
    """Gathers a :class:`RobotState` from a backend's tensors, with precomputed indices.

    Args:
        indices: the model's :class:`Go2Indices`.
        device: where the backend's tensors live (the index tensors go there).
    """

    def __init__(self, indices: Go2Indices, device: torch.device | str | None = None):
        self.indices = indices
        i = indices
        self._index = {}
        for name, values in (("joint_qpos", i.joint_qpos), ("joint_qvel", i.joint_qvel), ("actuators", i.actuators),
                             ("foot_geoms", i.foot_geoms)):
            self._index[name] = (torch.as_tensor(values, dtype=torch.long), index_as_slice(values))
        # Contact sensors write (found, fx, fy, fz) blocks: the force is the 3 values after
        # "found". Blocks laid out evenly are read as a strided view, else gathered.
        # Several sensors per collision body (a body holding a foot) are summed per body.
        self._collision_body = torch.as_tensor(i.collision_sensor_body, dtype=torch.long)
        self._collision_per_body = bool(torch.equal(self._collision_body, torch.arange(len(self._collision_body))))
        for name, adr in (("foot_force", i.foot_sensor_adr), ("collision_force", i.collision_sensor_adr)):
            self._index[name] = (torch.as_tensor(adr, dtype=torch.long)[:, None] + torch.arange(1, 4),
                                 index_as_slice(adr) if index_as_slice(adr) is not None and index_as_slice(adr).step == 4 else None)
        if device is not None:
            self._index = {name: (index.to(device), as_slice) for name, (index, as_slice) in self._index.items()}
            self._collision_body = self._collision_body.to(device)

    def _take(self, x: torch.Tensor, name: str) -> torch.Tensor:
        index, as_slice = self._index[name]
        return take(x, 1, index, as_slice)

    def _forces(self, sensordata: torch.Tensor, name: str) -> torch.Tensor:
        index, blocks = self._index[name]
        if blocks is not None:
            count = index.shape[0]
            return sensordata[:, blocks.start : blocks.start + 4 * count].unflatten(1, (count, 4))[..., 1:4]
        return sensordata.index_select(1, index.reshape(-1)).unflatten(1, index.shape)

    def read(self, sim, env_ids: torch.Tensor | None = None, derived: bool = True) -> RobotState:
        """Read the current state of ``sim`` (a :class:`SimBackend`), of ``env_ids`` or all envs.

        The simulator's arrays are copied once each (they change at the next step);
        every field of the state is a view of those private copies.

        Args:
            sim: the backend.
            env_ids: the environments to read, or None for all.
            derived: also read what MuJoCo derives from the state (joint torques, foot
                positions, contact forces). With ``False`` those fields are zeros: for
                simulations whose state was just written, before any forward, where
                they would be stale.
        """
        i = self.indices

        def own(x: torch.Tensor) -> torch.Tensor:
            return x.clone() if env_ids is None else x[env_ids]

        qpos, qvel = own(sim.qpos), own(sim.qvel)
        n = qpos.shape[0]
        if derived:
            sensors = own(sim.sensordata)
            joint_torque = own(self._take(sim.actuator_force, "actuators"))
            foot_pos = own(self._take(sim.geom_xpos, "foot_geoms"))
            foot_force = self._forces(sensors, "foot_force")
            collision_force = self._collision_forces(sensors)
        else:
            feet, bodies = len(go2.LEGS), len(go2.COLLISION_BODIES)
            zeros = qpos.new_zeros(n, go2.NUM_JOINTS + 3 * (2 * feet + bodies))  # one buffer, disjoint views
            joint_torque, foot_pos, foot_force, collision_force = zeros.split(
                [go2.NUM_JOINTS, 3 * feet, 3 * feet, 3 * bodies], dim=1)
            foot_pos, foot_force = foot_pos.unflatten(1, (feet, 3)), foot_force.unflatten(1, (feet, 3))
            collision_force = collision_force.unflatten(1, (bodies, 3))
        return RobotState.from_base(
            base_pos=qpos[:, i.base_qpos : i.base_qpos + 3],
            base_quat=qpos[:, i.base_qpos + 3 : i.base_qpos + 7],
            # MuJoCo's free joint: linear velocity in the world frame, angular in the body frame.
            base_lin_vel_world=qvel[:, i.base_qvel : i.base_qvel + 3],
            base_ang_vel=qvel[:, i.base_qvel + 3 : i.base_qvel + 6],
            joint_pos=self._take(qpos, "joint_qpos"),
            joint_vel=self._take(qvel, "joint_qvel"),
            joint_torque=joint_torque,
            foot_pos=foot_pos,
            foot_force=foot_force,
            collision_force=collision_force,
        )

    def _collision_forces(self, sensors: torch.Tensor) -> torch.Tensor:
        forces = self._forces(sensors, "collision_force")
        if self._collision_per_body:
            return forces
        per_body = forces.new_zeros(forces.shape[0], len(go2.COLLISION_BODIES), 3)
        return per_body.index_add_(1, self._collision_body, forces)
