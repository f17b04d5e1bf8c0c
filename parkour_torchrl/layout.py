"""The observation layout: names, widths, order and scales, defined once.

Every slice of an observation anywhere in the library (the env that writes it,
the noise presets, the modules that read it, the deploy code) is derived from the
tables here. The actor input of the paper (o_t in R^591) is::

    proprio (48) | heading (2) | perception latent (32) | physics latent (20)
    | robot latent (9) | proprio history (10 x 48 = 480)

The env writes ``proprio`` as a nested TensorDict with one entry per component
(so that a transform can noise or flip one component by key), in the order of
:data:`PROPRIO_LAYOUT`; concatenating the entries in that order gives the 48-vector.
"""

from __future__ import annotations

from parkour_torchrl.robots.go2 import NUM_JOINTS

# (component, width, scale applied by the env before writing it). EP's scales.
PROPRIO_LAYOUT: tuple[tuple[str, int, float], ...] = (
    ("ang_vel", 3, 0.25),  # base angular velocity, body frame
    ("rotation", 2, 1.0),  # roll, pitch
    ("command", 3, 1.0),  # forward-velocity command, padded with two zeros
    ("joint_pos", NUM_JOINTS, 1.0),  # q - q_default
    ("joint_vel", NUM_JOINTS, 0.05),
    ("last_action", NUM_JOINTS, 1.0),
    ("foot_contact", 4, 1.0),  # +-0.5 (contact - 0.5)
)
PROPRIO_KEYS: tuple[str, ...] = tuple(name for name, _, _ in PROPRIO_LAYOUT)
PROPRIO_DIMS: dict[str, int] = {name: width for name, width, _ in PROPRIO_LAYOUT}
PROPRIO_SCALES: dict[str, float] = {name: scale for name, _, scale in PROPRIO_LAYOUT}
PROPRIO_DIM: int = sum(PROPRIO_DIMS.values())  # 48


def proprio_slice(name: str) -> slice:
    """Slice of component ``name`` inside the concatenated 48-vector."""
    start = 0
    for key, width, _ in PROPRIO_LAYOUT:
        if key == name:
            return slice(start, start + width)
        start += width
    raise KeyError(f"unknown proprio component {name!r}; expected one of {PROPRIO_KEYS}")


HEADING_DIM: int = 2  # delta_yaw to the current goal and to the next goal
# Scandots (EP): x in -0.45..1.20 step 0.15 (12), y in -0.75..0.75 step 0.15 (11).
SCANDOTS_X: tuple[float, ...] = tuple(round(-0.45 + 0.15 * i, 4) for i in range(12))
SCANDOTS_Y: tuple[float, ...] = tuple(round(-0.75 + 0.15 * i, 4) for i in range(11))
SCANDOTS_DIM: int = len(SCANDOTS_X) * len(SCANDOTS_Y)  # 132
# e_phys: COM offset 3, added mass 1, friction 1, motor strengths Kp 12 and Kd 12.
PRIV_PHYS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("com_offset", 3),
    ("added_mass", 1),
    ("friction", 1),
    ("kp_strength", NUM_JOINTS),
    ("kd_strength", NUM_JOINTS),
)
PRIV_PHYS_DIM: int = sum(w for _, w in PRIV_PHYS_LAYOUT)  # 29
# What e_phys reports is the sampled value minus this centre, per component: the motor
# strengths are centred at 0 (EP legged_robot.py, compute_observations: motor_strength - 1).
PRIV_PHYS_CENTER: dict[str, float] = {"kp_strength": 1.0, "kd_strength": 1.0}
PRIV_ROBOT_DIM: int = 9  # base linear velocity (3, scaled by LIN_VEL_SCALE) + 6 zeros
LIN_VEL_SCALE: float = 2.0
HISTORY_LEN: int = 10

PERCEPTION_LATENT_DIM: int = 32
PHYS_LATENT_DIM: int = 20
ROBOT_LATENT_DIM: int = PRIV_ROBOT_DIM

# Order of the actor input; widths add up to ACTOR_INPUT_DIM.
ACTOR_INPUT_LAYOUT: tuple[tuple[str, int], ...] = (
    ("proprio", PROPRIO_DIM),
    ("heading", HEADING_DIM),
    ("perception_latent", PERCEPTION_LATENT_DIM),
    ("phys_latent", PHYS_LATENT_DIM),
    ("robot_latent", ROBOT_LATENT_DIM),
    ("proprio_history", HISTORY_LEN * PROPRIO_DIM),
)
ACTOR_INPUT_DIM: int = sum(w for _, w in ACTOR_INPUT_LAYOUT)  # 591


def actor_input_slice(name: str) -> slice:
    """Slice of part ``name`` inside the 591-wide actor input (:data:`ACTOR_INPUT_LAYOUT`)."""
    start = 0
    for key, width in ACTOR_INPUT_LAYOUT:
        if key == name:
            return slice(start, start + width)
        start += width
    raise KeyError(f"unknown actor input part {name!r}; expected one of {[k for k, _ in ACTOR_INPUT_LAYOUT]}")

ACTION_DIM: int = NUM_JOINTS

# Observation noise of paper Table II, in physical units. Multiply by the
# component's PROPRIO_SCALES entry to get the std in observation units.
PAPER_NOISE_STD: dict[str, float] = {
    "rotation": 0.025,
    "joint_pos": 0.01,
    "joint_vel": 1.5,
    "ang_vel": 0.2,
}
PAPER_CONTACT_FLIP_PROB: float = 0.05

# TensorDict keys written by the env (nested keys are tuples).
PROPRIO_KEY = "proprio"
HEADING_KEY = "heading"
SCANDOTS_KEY = "scandots"
PRIV_PHYS_KEY = "priv_phys"
PRIV_ROBOT_KEY = "priv_robot"
CRITIC_PROPRIO_KEY = ("critic", "proprio")  # noise-free flat 48-vector
REWARD_TERMS_KEY = "reward_terms"
DEPTH_KEY = "depth"  # metric depth (..., 1, 120, 160), phase 2
DEPTH_HEIGHT, DEPTH_WIDTH = 120, 160
DEPTH_PROCESSED_HW: tuple[int, int] = (58, 87)

assert PROPRIO_DIM == 48 and SCANDOTS_DIM == 132 and PRIV_PHYS_DIM == 29
assert ACTOR_INPUT_DIM == 591
