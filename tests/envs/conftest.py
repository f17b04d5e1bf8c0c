import pytest
import torch

from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.sim.ops import yaw_to_quat


def _state(n=4, *, base_pos=None, yaw=None, quat=None, lin_vel_world=None, ang_vel=None, joint_pos=None,
           joint_vel=None, joint_torque=None, foot_pos=None, foot_force=None, collision_force=None):
    z = torch.zeros
    if quat is None:
        quat = yaw_to_quat(torch.zeros(n, dtype=torch.float64) if yaw is None else torch.as_tensor(yaw, dtype=torch.float64))
    return RobotState.from_base(
        base_pos=z(n, 3, dtype=torch.float64) if base_pos is None else base_pos,
        base_quat=quat.to(torch.float64),
        base_lin_vel_world=z(n, 3, dtype=torch.float64) if lin_vel_world is None else lin_vel_world,
        base_ang_vel=z(n, 3, dtype=torch.float64) if ang_vel is None else ang_vel,
        joint_pos=z(n, 12, dtype=torch.float64) if joint_pos is None else joint_pos,
        joint_vel=z(n, 12, dtype=torch.float64) if joint_vel is None else joint_vel,
        joint_torque=z(n, 12, dtype=torch.float64) if joint_torque is None else joint_torque,
        foot_pos=z(n, 4, 3, dtype=torch.float64) if foot_pos is None else foot_pos,
        foot_force=z(n, 4, 3, dtype=torch.float64) if foot_force is None else foot_force,
        collision_force=z(n, 9, 3, dtype=torch.float64) if collision_force is None else collision_force,
    )


@pytest.fixture
def make_state():
    """Factory of hand-built RobotStates (float64, upright, at rest unless told)."""
    return _state
