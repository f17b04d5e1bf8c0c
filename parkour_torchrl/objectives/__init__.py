"""Losses and optimisation helpers for training the parkour policies.

Any MoE policy in a TorchRL pipeline: :class:`MoEPPOLoss` (``ClipPPOLoss`` that adds the
policy's auxiliary losses and replays the routing noise of collection).

Phase 1 (the privileged PPO teacher): :class:`TeacherPPOLoss` (a :class:`MoEPPOLoss` plus the actor's auxiliary losses, such as the MoE's load-balancing
loss, the ROA regulariser and the velocity estimator's MSE), :class:`HistoryEncoderLoss` (the periodic ROA
history-encoder update), :func:`roa_coefficient` and
:class:`AdaptiveKLLearningRate` (EP's KL-tracking learning rate).

Phase 2 (the depth student): :class:`DAggerLoss` (the student's action against the
frozen teacher's deterministic one, the yaw estimate against the heading, the
actor's auxiliary losses).

Both read an actor's auxiliary losses through :mod:`parkour_torchrl.modules.auxiliary`
(the MoE's load-balancing loss is one), so a new actor needs no change here.
``minibatches`` (the shuffled split behind :func:`ppo_update`) stays in
:mod:`parkour_torchrl.objectives.update`.
"""

from parkour_torchrl.objectives.adaptive_kl import AdaptiveKLLearningRate
from parkour_torchrl.objectives.dagger import DAggerLoss, dagger_update, depth_code_metrics
from parkour_torchrl.objectives.moe_ppo import MoEPPOLoss
from parkour_torchrl.objectives.ppo import TeacherPPOLoss, total_loss
from parkour_torchrl.objectives.update import annealed_lr, history_encoder_update, normalize_advantage, ppo_update
from parkour_torchrl.objectives.roa import (
    ROA_MAX_COEFF,
    ROA_RAMP_ITERATIONS,
    ROA_START_ITERATION,
    HistoryEncoderLoss,
    roa_coefficient,
)

__all__ = [
    "AdaptiveKLLearningRate",
    "DAggerLoss",
    "annealed_lr",
    "dagger_update",
    "depth_code_metrics",
    "HistoryEncoderLoss",
    "MoEPPOLoss",
    "ROA_MAX_COEFF",
    "ROA_RAMP_ITERATIONS",
    "ROA_START_ITERATION",
    "TeacherPPOLoss",
    "history_encoder_update",
    "normalize_advantage",
    "ppo_update",
    "roa_coefficient",
    "total_loss",
]
