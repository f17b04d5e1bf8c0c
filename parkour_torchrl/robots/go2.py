"""Unitree Go2: the constants every other part of the library imports.

This module is the single source of truth for the joint order, the default pose,
the PD gains, the torque and velocity limits, the action scale, every body's mass,
centre of mass and inertia, and the names of the bodies the rewards and terminations
refer to. Figures come from Unitree's Go2 model (its URDF, as listed in MuJoCo
Menagerie's ``unitree_go2``) and from Extreme Parkour's Go2 configuration.

Joint order (used for actions, observations and model actuators alike)::

    FL_hip, FL_thigh, FL_calf, FR_hip, FR_thigh, FR_calf,
    RL_hip, RL_thigh, RL_calf, RR_hip, RR_thigh, RR_calf

Extreme Parkour permutes to FR, FL, RR, RL inside its policy; this library does not.
"""

from __future__ import annotations

LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
JOINT_TYPES: tuple[str, ...] = ("hip", "thigh", "calf")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}_joint" for leg in LEGS for j in JOINT_TYPES)
NUM_JOINTS: int = len(JOINT_NAMES)  # 12

BASE_BODY: str = "base"
FOOT_BODIES: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEGS)
THIGH_BODIES: tuple[str, ...] = tuple(f"{leg}_thigh" for leg in LEGS)
CALF_BODIES: tuple[str, ...] = tuple(f"{leg}_calf" for leg in LEGS)
HIP_BODIES: tuple[str, ...] = tuple(f"{leg}_hip" for leg in LEGS)
# Bodies whose contact is penalised by the ``collision`` reward (paper Table III:
# base, thigh, calf; the simplified model has no head).
COLLISION_BODIES: tuple[str, ...] = (BASE_BODY, *THIGH_BODIES, *CALF_BODIES)
# Indices, in JOINT_NAMES order, of the hip (abduction) joints: the ``hip_pos`` reward.
HIP_JOINT_IDS: tuple[int, ...] = tuple(i for i, n in enumerate(JOINT_NAMES) if "_hip_" in n)

# Default pose (EP): hip +-0.1 (left legs +), thigh 0.8 front / 1.0 rear, calf -1.5.
DEFAULT_JOINT_POS: dict[str, float] = {
    "FL_hip_joint": 0.1, "FL_thigh_joint": 0.8, "FL_calf_joint": -1.5,
    "FR_hip_joint": -0.1, "FR_thigh_joint": 0.8, "FR_calf_joint": -1.5,
    "RL_hip_joint": 0.1, "RL_thigh_joint": 1.0, "RL_calf_joint": -1.5,
    "RR_hip_joint": -0.1, "RR_thigh_joint": 1.0, "RR_calf_joint": -1.5,
}
DEFAULT_JOINT_POS_VEC: tuple[float, ...] = tuple(DEFAULT_JOINT_POS[n] for n in JOINT_NAMES)
# Base height above the terrain origin at spawn (EP: 0.42 m).
SPAWN_HEIGHT: float = 0.42
# Added to every joint's default position at reset, u[low, high] rad, then clipped to
# the joint's range (EP legged_robot.py, _reset_dofs: default_dof_pos + u[0, 0.9]).
RESET_JOINT_NOISE: tuple[float, float] = (0.0, 0.9)
# The forward-velocity command is resampled every this many seconds of an episode
# (EP legged_robot_config.py, commands.resampling_time).
COMMAND_RESAMPLE_S: float = 6.0

# PD law tau = s_p*Kp*(q_target - q) - s_d*Kd*qdot (EP / RPL Go2).
KP: float = 40.0
KD: float = 1.0
# q_target = q_default + ACTION_SCALE * a, with a clipped to +-ACTION_CLIP (EP).
ACTION_SCALE: float = 0.25
ACTION_CLIP: float = 4.8

# Limits per joint type (Menagerie / Unitree URDF).
TORQUE_LIMIT: dict[str, float] = {"hip": 23.7, "thigh": 23.7, "calf": 45.43}
VELOCITY_LIMIT: dict[str, float] = {"hip": 30.1, "thigh": 30.1, "calf": 15.7}
TORQUE_LIMIT_VEC: tuple[float, ...] = tuple(TORQUE_LIMIT[n.split("_")[1]] for n in JOINT_NAMES)
VELOCITY_LIMIT_VEC: tuple[float, ...] = tuple(VELOCITY_LIMIT[n.split("_")[1]] for n in JOINT_NAMES)
JOINT_RANGE: dict[str, tuple[float, float]] = {
    "hip": (-1.0472, 1.0472),
    "front_thigh": (-1.5708, 3.4907),
    "rear_thigh": (-0.5236, 4.5379),
    "calf": (-2.7227, -0.83776),
}

# --- Inertial figures: Unitree's published Go2 model (its URDF, as listed in MuJoCo
# Menagerie's unitree_go2/go2.xml). Per body: mass (kg), centre of mass in the body
# frame (m), principal moments of inertia (kg m^2) and the orientation of those
# principal axes in the body frame (quaternion w, x, y, z). COM and quaternions are
# given per leg as Unitree lists them: right legs mirror left ones in y, rear hips
# mirror front ones in x (the quaternions are mirror images up to a relabelling of
# the principal axes; tests/robots checks the mirrored inertia tensors agree); rear
# thighs and calves are the front ones'.
BASE_MASS: float = 6.921
BASE_COM: tuple[float, float, float] = (0.021112, 0.0, -0.005366)
BASE_INERTIA: tuple[float, float, float] = (0.107027, 0.0980771, 0.0244531)
BASE_INERTIA_QUAT: tuple[float, float, float, float] = (-0.000543471, 0.713435, -0.00173769, 0.700719)

HIP_MASS: float = 0.678
HIP_INERTIA: tuple[float, float, float] = (0.00088403, 0.000596003, 0.000479967)
HIP_COM: dict[str, tuple[float, float, float]] = {
    "FL": (-0.0054, 0.00194, -0.000105), "FR": (-0.0054, -0.00194, -0.000105),
    "RL": (0.0054, 0.00194, -0.000105), "RR": (0.0054, -0.00194, -0.000105),
}
HIP_INERTIA_QUAT: dict[str, tuple[float, float, float, float]] = {
    "FL": (0.497014, 0.499245, 0.505462, 0.498237), "FR": (0.498237, 0.505462, 0.499245, 0.497014),
    "RL": (0.505462, 0.498237, 0.497014, 0.499245), "RR": (0.499245, 0.497014, 0.498237, 0.505462),
}

def _front_equals_rear(left: tuple[float, ...], right: tuple[float, ...]) -> dict[str, tuple[float, ...]]:
    """Per-leg figures of a link whose rear legs repeat the front ones: FL = RL, FR = RR."""
    return {"FL": left, "FR": right, "RL": left, "RR": right}


THIGH_MASS: float = 1.152
THIGH_INERTIA: tuple[float, float, float] = (0.00594973, 0.00584149, 0.000878787)
THIGH_COM: dict[str, tuple[float, float, float]] = _front_equals_rear(
    left=(-0.00374, -0.0223, -0.0327), right=(-0.00374, 0.0223, -0.0327))
THIGH_INERTIA_QUAT: dict[str, tuple[float, float, float, float]] = _front_equals_rear(
    left=(0.829533, 0.0847635, -0.0200632, 0.551623), right=(0.551623, -0.0200632, 0.0847635, 0.829533))

# The calf's figures include the foot (Unitree's foot link is fixed to the calf).
CALF_MASS: float = 0.241352
CALF_INERTIA: tuple[float, float, float] = (0.0014901, 0.00146356, 5.31397e-05)
CALF_COM: dict[str, tuple[float, float, float]] = _front_equals_rear(
    left=(0.00629595, -0.000622121, -0.141417), right=(0.00629595, 0.000622121, -0.141417))
CALF_INERTIA_QUAT: dict[str, tuple[float, float, float, float]] = _front_equals_rear(
    left=(0.710672, 0.00154099, -0.00450087, 0.703508), right=(0.703508, -0.00450087, 0.00154099, 0.710672))

TOTAL_MASS: float = BASE_MASS + 4 * (HIP_MASS + THIGH_MASS + CALF_MASS)  # 15.206 kg

# Kinematics (m), left/front signs positive.
HIP_OFFSET: tuple[float, float, float] = (0.1934, 0.0465, 0.0)  # base -> hip joint
THIGH_OFFSET: tuple[float, float, float] = (0.0, 0.0955, 0.0)  # hip -> thigh joint
CALF_OFFSET: tuple[float, float, float] = (0.0, 0.0, -0.213)  # thigh -> calf joint
FOOT_OFFSET: tuple[float, float, float] = (-0.002, 0.0, -0.213)  # calf -> foot centre
FOOT_RADIUS: float = 0.022
BASE_HALF_SIZE: tuple[float, float, float] = (0.188, 0.047, 0.057)  # collision box

# Timing (EP, legged_gym/envs/base/legged_robot_config.py: sim.dt, control.decimation).
SIM_DT: float = 0.005
DECIMATION: int = 4
POLICY_DT: float = SIM_DT * DECIMATION  # 0.02 s, 50 Hz
EPISODE_LENGTH_S: float = 20.0

# --- Figures the MuJoCo model builder (robots/go2_model.py) needs besides the above ---
# Collision primitives (paper: no hip collisions, one calf segment, no head).
THIGH_COLLISION_HALF_SIZE: tuple[float, float, float] = (0.017, 0.01225, 0.1065)  # box, centred at z=-0.1065
CALF_COLLISION_RADIUS: float = 0.012  # capsule from the calf joint towards the foot
# Reflected rotor inertia on every leg joint (Menagerie: 0.01); it also keeps the
# light calf stable at dt 0.005 with the explicit PD law.
JOINT_ARMATURE: float = 0.01
FOOT_CONTACT_THRESHOLD_N: float = 2.0  # EP: a foot is in contact when |f| > 2 N
COLLISION_FORCE_THRESHOLD_N: float = 0.1  # paper Table III collision term
