"""Regularised online adaptation (ROA; EP, rsl_rl/algorithms/ppo.py, ``PPO.update`` and ``update_dagger``).

Two pieces:

* :func:`roa_coefficient`, the schedule of the regulariser that pulls the
  privileged physics latent towards the history encoder's estimate,
  ``c = c_max * clip((it - start) / ramp, 0, 1)`` (EP: 0.1, 2000, 3000); the
  regulariser itself is part of :class:`~parkour_torchrl.objectives.TeacherPPOLoss`.
* :class:`HistoryEncoderLoss`, the loss that trains the history encoder alone to
  imitate the (stopped-gradient) privileged latent, applied every
  ``HISTORY_UPDATE_EVERY`` iterations with its own optimizer (EP's "dagger" update).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from parkour_torchrl.modules.teacher import HISTORY_LATENT_KEY, PHYS_LATENT_KEY

ROA_MAX_COEFF: float = 0.1
ROA_START_ITERATION: int = 2000
ROA_RAMP_ITERATIONS: int = 3000
HISTORY_UPDATE_EVERY: int = 20


def roa_coefficient(
    iteration: int | torch.Tensor,
    *,
    max_coeff: float = ROA_MAX_COEFF,
    start: int = ROA_START_ITERATION,
    ramp: int = ROA_RAMP_ITERATIONS,
) -> torch.Tensor:
    """The ROA regulariser weight at a PPO iteration: ``max_coeff * clip((it - start) / ramp, 0, 1)``.

    Args:
        iteration: the PPO iteration (0-based).
        max_coeff: the weight reached after the ramp (EP 0.1).
        start: the iteration where the ramp starts (EP 2000).
        ramp: the number of iterations of the linear ramp (EP 3000); 0 is a step.

    Examples:
        >>> float(roa_coefficient(2000)), float(roa_coefficient(3500)), float(roa_coefficient(10_000))
        (0.0, 0.05000000074505806, 0.10000000149011612)
    """
    if ramp < 0:
        raise ValueError(f"ramp must be >= 0, got {ramp}")
    it = torch.as_tensor(iteration, dtype=torch.float32)
    if ramp == 0:
        return torch.where(it >= start, max_coeff, 0.0).float()
    return max_coeff * ((it - start) / ramp).clamp(0.0, 1.0)


class HistoryEncoderLoss(LossModule):
    """Trains the history encoder to regress the privileged physics latent.

    ``loss_history = || sg(z_priv) - z_hist ||_2`` (mean over the batch), where
    ``z_priv`` is the physics encoder on ``priv_phys`` (no gradient) and ``z_hist``
    the history encoder on the proprio history. Only the history encoder gets
    gradients, so give its optimizer ``history_encoder.parameters()``.

    Args:
        physics_encoder: module writing the privileged latent (``phys_latent``).
        history_encoder: module writing ``history_latent``.

    Examples:
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> model = TeacherModel("mlp_small")
        >>> loss = HistoryEncoderLoss(model.physics_encoder, model.history_encoder)
        >>> out = loss(example_teacher_observation(8))
        >>> out["loss_history"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys: ``phys_latent`` and ``history_latent``."""

        phys_latent: NestedKey = PHYS_LATENT_KEY
        history_latent: NestedKey = HISTORY_LATENT_KEY

    default_keys = _AcceptedKeys

    def __init__(self, physics_encoder: TensorDictModule, history_encoder: TensorDictModule) -> None:
        super().__init__()
        self.physics_encoder = physics_encoder
        self.history_encoder = history_encoder

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def out_keys(self) -> list[str]:
        return ["loss_history"]

    @property
    def minibatch_keys(self) -> list[NestedKey]:
        """The entries that :meth:`forward` reads (what a minibatch needs to hold)."""
        return list(dict.fromkeys([*self.physics_encoder.in_keys, *self.history_encoder.in_keys]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        td = tensordict.select(*self.physics_encoder.in_keys, *self.history_encoder.in_keys, strict=True)
        with torch.no_grad():
            z_priv = self.physics_encoder(td.copy()).get(self.tensor_keys.phys_latent)
        z_hist = self.history_encoder(td).get(self.tensor_keys.history_latent)
        loss = (z_priv - z_hist).norm(p=2, dim=-1).mean()
        return TensorDict({"loss_history": loss})
