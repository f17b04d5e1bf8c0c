"""Batched TorchRL environments of Go2 parkour on MuJoCo."""

from parkour_torchrl.envs.backends.base import SimBackend
from parkour_torchrl.envs.backends.mujoco_batch import MujocoBatchBackend
from parkour_torchrl.envs.parkour_env import ParkourEnv
from parkour_torchrl.envs.randomization import Randomization

__all__ = ["ParkourEnv", "Randomization", "SimBackend", "MujocoBatchBackend"]
