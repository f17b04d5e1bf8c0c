"""Batched TorchRL environments of Go2 parkour on MuJoCo, and what an extension of them needs.

``ParkourEnv`` is configured by a :class:`ParkourEnvConfig` (or the same fields as
keyword arguments). Its rewards and terminations are named terms: a
:class:`RewardTerm` / :class:`TerminationTerm` is a function of a typed context
(:class:`RewardContext`, :class:`TerminationContext`) with its weight or kind and
parameters; :data:`PAPER_REWARD_TERMS` and :data:`EP_TERMINATION_TERMS` are the
defaults, and a term of your own goes in through the ``rewards`` / ``terminations``
settings. The simulator is a :class:`SimBackend`.
"""

from parkour_torchrl.envs.backends.base import SimBackend
from parkour_torchrl.envs.backends.mujoco_batch import MujocoBatchBackend
from parkour_torchrl.envs.config import ParkourEnvConfig
from parkour_torchrl.envs.parkour_env import ParkourEnv
from parkour_torchrl.envs.randomization import Randomization
from parkour_torchrl.envs.rewards import PAPER_REWARD_TERMS, ContextInput, RewardContext, RewardTerm
from parkour_torchrl.envs.terminations import (
    EP_TERMINATION_TERMS,
    TerminationContext,
    TerminationTerm,
    ep_termination_terms,
)

__all__ = [
    "EP_TERMINATION_TERMS",
    "PAPER_REWARD_TERMS",
    "ContextInput",
    "MujocoBatchBackend",
    "ParkourEnv",
    "ParkourEnvConfig",
    "Randomization",
    "RewardContext",
    "RewardTerm",
    "SimBackend",
    "TerminationContext",
    "TerminationTerm",
    "ep_termination_terms",
]
