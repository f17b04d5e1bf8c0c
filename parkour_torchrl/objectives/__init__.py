"""Losses and optimisation helpers for training the parkour policies.

Phase 1 (the privileged PPO teacher): :class:`TeacherPPOLoss` (torchrl's
``ClipPPOLoss`` plus the MoE load-balancing loss, the ROA regulariser and the
velocity estimator's MSE), :class:`HistoryEncoderLoss` (the periodic ROA
history-encoder update), :func:`roa_coefficient` and
:class:`AdaptiveKLLearningRate` (EP's KL-tracking learning rate).

Phase 2 (the depth student): :class:`DAggerLoss` (the student's action against the
frozen teacher's deterministic one, the yaw estimate against the heading, the MoE
load-balancing loss).
"""

from parkour_torchrl.objectives.adaptive_kl import AdaptiveKLLearningRate
from parkour_torchrl.objectives.dagger import DAggerLoss, dagger_update
from parkour_torchrl.objectives.ppo import TeacherPPOLoss, total_loss
from parkour_torchrl.objectives.update import history_encoder_update, minibatches, normalize_advantage, ppo_update
from parkour_torchrl.objectives.roa import (
    HISTORY_UPDATE_EVERY,
    ROA_MAX_COEFF,
    ROA_RAMP_ITERATIONS,
    ROA_START_ITERATION,
    HistoryEncoderLoss,
    roa_coefficient,
)

__all__ = [
    "AdaptiveKLLearningRate",
    "DAggerLoss",
    "dagger_update",
    "HISTORY_UPDATE_EVERY",
    "HistoryEncoderLoss",
    "ROA_MAX_COEFF",
    "ROA_RAMP_ITERATIONS",
    "ROA_START_ITERATION",
    "TeacherPPOLoss",
    "history_encoder_update",
    "minibatches",
    "normalize_advantage",
    "ppo_update",
    "roa_coefficient",
    "total_loss",
]
