"""Batched TorchRL environments of Go2 parkour on MuJoCo, and what an extension of them needs.

``ParkourEnv`` is configured by a :class:`ParkourEnvConfig` (or the same fields as
keyword arguments). Its rewards and terminations are named terms: a
:class:`RewardTerm` / :class:`TerminationTerm` is a function of a typed context
(:class:`RewardContext`, :class:`TerminationContext`) with its weight or kind and
parameters; :data:`PAPER_REWARD_TERMS` and :data:`EP_TERMINATION_TERMS` are the
defaults, and a term of your own goes in through the ``rewards`` / ``terminations``
settings. What it remembers of each env between steps is one :class:`EpisodeState`;
command resampling and pushes are :class:`EventTerm` s on a clock (``env.events``).
The simulator under it is a :class:`~parkour_torchrl.sim.SimBackend` (:mod:`parkour_torchrl.sim`).
"""

from parkour_torchrl.envs.config import ParkourEnvConfig
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.events import EventContext, EventTerm
from parkour_torchrl.envs.parkour_env import ParkourEnv
from parkour_torchrl.envs.randomization import Randomization
from parkour_torchrl.envs.rewards import PAPER_REWARD_TERMS, RewardContext, RewardTerm
from parkour_torchrl.envs.terminations import (
    EP_TERMINATION_TERMS,
    TerminationContext,
    TerminationTerm,
    ep_termination_terms,
)
from parkour_torchrl.envs.terms import ContextInput, EnvView

__all__ = [
    "EP_TERMINATION_TERMS",
    "EnvView",
    "EpisodeState",
    "EventContext",
    "EventTerm",
    "PAPER_REWARD_TERMS",
    "ContextInput",
    "ParkourEnv",
    "ParkourEnvConfig",
    "Randomization",
    "RewardContext",
    "RewardTerm",
    "TerminationContext",
    "TerminationTerm",
    "ep_termination_terms",
]
