"""Simulator backends behind :class:`SimBackend`."""

from parkour_torchrl.envs.backends.base import SimBackend
from parkour_torchrl.envs.backends.mujoco_batch import MujocoBatchBackend

__all__ = ["SimBackend", "MujocoBatchBackend"]
