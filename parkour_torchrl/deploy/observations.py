"""The policy's proprioceptive inputs from a plain ``MjModel``/``MjData``, as the robot would build them.

What the robot measures (base orientation and angular velocity, joint positions and
velocities, foot contact forces) is read from the raw MuJoCo state through
:class:`~parkour_torchrl.robots.go2_model.Go2Indices`; the vector is then assembled by
the env's own observation terms (:mod:`parkour_torchrl.envs.observations`: scales,
order and the contact filter of :mod:`parkour_torchrl.layout`), so that a layout
change reaches both sides. :class:`ProprioHistory` keeps the ten vectors before the
current one, padded with the episode's first, as the teacher's ``CatFrames``
transform does; :class:`DeployObservations` ties them together per policy step.
"""

from __future__ import annotations

from collections import deque

import mujoco
import numpy as np
import torch

from parkour_torchrl import layout
from parkour_torchrl.envs import observations as obs_fns
from parkour_torchrl.envs.goals import GoalTracker
from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices

__all__ = ["DeployObservations", "ProprioHistory", "read_robot_state"]


def read_robot_state(model: mujoco.MjModel, data: mujoco.MjData, indices: Go2Indices | None = None) -> RobotState:
    """The Go2's :class:`~parkour_torchrl.envs.state.RobotState` (batch of one, float64) from raw MuJoCo arrays.

    Joint torques and the non-foot collision forces, which a robot does not observe,
    are zeros.

    Examples:
        >>> import mujoco
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> model = build_go2_model()
        >>> data = mujoco.MjData(model)
        >>> data.qpos[2] = 0.42
        >>> mujoco.mj_forward(model, data)
        >>> state = read_robot_state(model, data)
        >>> state.base_pos.shape, round(float(state.base_pos[0, 2]), 2), state.joint_pos.shape
        (torch.Size([1, 3]), 0.42, torch.Size([1, 12]))
    """
    i = Go2Indices.from_model(model) if indices is None else indices
    qpos, qvel = torch.from_numpy(data.qpos.copy())[None], torch.from_numpy(data.qvel.copy())[None]
    # contact sensors write (found, fx, fy, fz)
    sensors = torch.from_numpy(data.sensordata.copy())
    foot_force = torch.stack([sensors[adr + 1 : adr + 4] for adr in i.foot_sensor_adr])[None]
    return RobotState.from_base(
        base_pos=qpos[:, i.base_qpos : i.base_qpos + 3],
        base_quat=qpos[:, i.base_qpos + 3 : i.base_qpos + 7],
        # the free joint: linear velocity in the world frame, angular in the body frame (the gyro's)
        base_lin_vel_world=qvel[:, i.base_qvel : i.base_qvel + 3],
        base_ang_vel=qvel[:, i.base_qvel + 3 : i.base_qvel + 6],
        joint_pos=qpos[:, list(i.joint_qpos)], joint_vel=qvel[:, list(i.joint_qvel)],
        joint_torque=torch.zeros(1, go2.NUM_JOINTS, dtype=torch.float64),
        foot_pos=torch.from_numpy(data.geom_xpos[list(i.foot_geoms)].copy())[None],
        foot_force=foot_force,
        collision_force=torch.zeros(1, len(go2.COLLISION_BODIES), 3, dtype=torch.float64),
    )


class ProprioHistory:
    """The ``HISTORY_LEN`` proprio vectors before the current one, oldest first, flat (480,).

    At :meth:`reset` every slot holds the episode's first vector, so that the history
    is padded with it (the teacher's ``CatFrames`` over 11 frames, newest dropped).

    Examples:
        >>> import torch
        >>> history = ProprioHistory(length=3, width=1)
        >>> history.reset(torch.tensor([0.0]))
        tensor([0., 0., 0.])
        >>> [history.push(torch.tensor([float(t)])).tolist() for t in (1, 2, 3, 4)]
        [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 2.0], [1.0, 2.0, 3.0]]
    """

    def __init__(self, length: int = layout.HISTORY_LEN, width: int = layout.PROPRIO_DIM) -> None:
        self.length, self.width = length, width
        self._frames: deque[torch.Tensor] = deque(maxlen=length + 1)

    def reset(self, first: torch.Tensor) -> torch.Tensor:
        """Start an episode whose first vector is ``first``; returns its (padded) history."""
        self._frames.clear()
        self._frames.extend([first] * (self.length + 1))
        return self.history()

    def push(self, current: torch.Tensor) -> torch.Tensor:
        """Add the current vector; returns the history before it."""
        self._frames.append(current)
        return self.history()

    def history(self) -> torch.Tensor:
        return torch.cat(list(self._frames)[:-1])


class DeployObservations:
    """One episode's proprio vector, history and heading, from ``MjData`` after each policy step.

    Keeps what the vector needs from the previous step (the last action, the raw foot
    contact for EP's filter) and the goals (the heading to the current and next goal,
    :class:`~parkour_torchrl.envs.goals.GoalTracker` with the env's reach radius and
    delay).

    Args:
        model: the MuJoCo model.
        goals: (num_goals, 3) the course's goals, world frame.
        command_vel: the forward-velocity command (m/s).
        goal_reach_radius: xy distance (m) that reaches a goal (the env's default 0.2).
        goal_reach_delay_s: s a goal stays reached before the next one activates (0.1).

    Examples:
        >>> import mujoco, torch
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> model = build_go2_model()
        >>> data = mujoco.MjData(model)
        >>> data.qpos[2] = 0.42
        >>> obs = DeployObservations(model, goals=torch.tensor([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]), command_vel=0.5)
        >>> proprio, history = obs.reset(data)
        >>> proprio.shape, history.shape, obs.heading().tolist()
        (torch.Size([48]), torch.Size([480]), [0.0, 0.0])
    """

    def __init__(self, model: mujoco.MjModel, goals: torch.Tensor, command_vel: float,
                 goal_reach_radius: float = 0.2, goal_reach_delay_s: float = 0.1) -> None:
        self.model = model
        self.indices = Go2Indices.from_model(model)
        self.default_joint_pos = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
        self.command_vel = torch.tensor([float(command_vel)], dtype=torch.float64)
        goals = torch.as_tensor(goals, dtype=torch.float64)
        self.goals = GoalTracker(1, goals.shape[0], goal_reach_radius, int(round(goal_reach_delay_s / go2.POLICY_DT)))
        self._tile_goals = goals[None]
        self.history = ProprioHistory()
        self.state: RobotState | None = None
        self.contact = torch.zeros(1, 4, dtype=torch.bool)  # filtered, as the observation shows it
        self._last_contact = torch.zeros(1, 4, dtype=torch.bool)
        self._last_action = torch.zeros(1, go2.NUM_JOINTS, dtype=torch.float64)

    def _proprio(self, data: mujoco.MjData, keep_contact: bool = True) -> torch.Tensor:
        self.state = read_robot_state(self.model, data, self.indices)
        raw, self.contact = obs_fns.foot_contact(self.state.foot_force, self._last_contact)
        if keep_contact:  # the env's reset observation leaves the first step's filter at no contact
            self._last_contact = raw
        components = obs_fns.proprio_components(self.state, self.command_vel, self.default_joint_pos,
                                                self._last_action, self.contact)
        return obs_fns.concat_proprio(components)[0].float()

    def reset(self, data: mujoco.MjData) -> tuple[torch.Tensor, torch.Tensor]:
        """The first ``(proprio (48,), history (480,))`` of an episode (state just placed, forward done)."""
        self._last_contact.zero_()
        self._last_action.zero_()
        self.goals.reset(torch.tensor([0]), self._tile_goals)
        proprio = self._proprio(data, keep_contact=False)
        return proprio, self.history.reset(proprio)

    def step(self, data: mujoco.MjData, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, bool]:
        """After a policy step that applied ``action`` (12,): ``(proprio, history, passed the last goal)``."""
        self._last_action = torch.as_tensor(action, dtype=torch.float64).reshape(1, -1)
        proprio = self._proprio(data)
        finished = bool(self.goals.update(self.state.base_pos)[0])
        return proprio, self.history.push(proprio), finished

    @property
    def goals_passed(self) -> int:
        """How many goals the episode has passed."""
        return int(self.goals.goal_index[0])

    def heading(self) -> torch.Tensor:
        """(2,) delta yaw to the current and the next goal (the env's ``heading``), at the current state."""
        yaws = obs_fns.goal_yaws(self.state.base_pos, self.goals.current(), self.goals.next())
        return obs_fns.heading(self.state.yaw, *yaws)[0].float()

    @staticmethod
    def finite(*tensors: torch.Tensor | np.ndarray) -> bool:
        """Whether every entry of every tensor is finite (the runner's NaN check)."""
        return all(bool(np.isfinite(np.asarray(t)).all()) for t in tensors)
