"""EP's adaptive-KL learning rate for PPO.

torch's schedulers change the learning rate on a fixed schedule or on a plateau of
a metric (``ReduceLROnPlateau`` only lowers it); none raises and lowers it to keep
the policy's KL step near a target, which is what EP / rsl_rl do, hence this
small class.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from parkour_torchrl.utils.distributed import all_reduce_mean


class AdaptiveKLLearningRate:
    """Scales the learning rate of some optimizer parameter groups to track a KL target.

    After each minibatch (rsl_rl's rule): if ``kl > 2 * target_kl`` the learning
    rate is divided by ``factor`` (not below ``min_lr``); if ``0 < kl < target_kl / 2``
    it is multiplied by ``factor`` (not above ``max_lr``). A KL of exactly 0 (or NaN)
    leaves it unchanged: the first minibatch of every iteration is measured before
    any gradient step, so its KL is 0 and says nothing about the step size. The
    learning rate lives in the optimizer's param groups, so ``optimizer.state_dict()``
    checkpoints it.

    Args:
        optimizer: the optimizer whose learning rate adapts.
        target_kl: the desired KL between the behaviour and the updated policy (EP 0.01).
        factor: multiplicative step (EP 1.5).
        min_lr: lower bound (EP 1e-5).
        max_lr: upper bound (EP 1e-2).
        param_groups: indices of the param groups to adapt; ``None`` adapts all.
        distributed: in a ``torch.distributed`` job, each :meth:`step` first averages
            the KL over the ranks (rsl_rl's multi-GPU ``PPO.update`` does the same), so
            that every rank moves its learning rate the same way; every rank must call
            :meth:`step` together. Alone, it changes nothing.

    Examples:
        >>> import torch
        >>> opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=2e-4)
        >>> sched = AdaptiveKLLearningRate(opt)
        >>> sched.step(0.1)  # KL far above target: lr / 1.5
        0.00013333333333333334
        >>> sched.step(0.001)  # KL far below: lr * 1.5
        0.0002
        >>> sched.step(0.0)  # no step taken yet (an iteration's first minibatch): unchanged
        0.0002
    """

    def __init__(
        self,
        optimizer: torch.optim.Optimizer,
        *,
        target_kl: float = 0.01,
        factor: float = 1.5,
        min_lr: float = 1e-5,
        max_lr: float = 1e-2,
        param_groups: Sequence[int] | None = None,
        distributed: bool = False,
    ) -> None:
        if not target_kl > 0:
            raise ValueError(f"target_kl must be > 0, got {target_kl}")
        if not factor > 1:
            raise ValueError(f"factor must be > 1, got {factor}")
        if not 0 < min_lr <= max_lr:
            raise ValueError(f"need 0 < min_lr <= max_lr, got min_lr={min_lr}, max_lr={max_lr}")
        n = len(optimizer.param_groups)
        self.param_groups = tuple(range(n)) if param_groups is None else tuple(param_groups)
        bad = [i for i in self.param_groups if not 0 <= i < n]
        if bad:
            raise ValueError(f"param_groups {bad} out of range; the optimizer has {n} groups")
        self.optimizer = optimizer
        self.target_kl = target_kl
        self.factor = factor
        self.min_lr = min_lr
        self.max_lr = max_lr
        self.distributed = bool(distributed)

    @property
    def lr(self) -> float:
        """The current learning rate of the first adapted group."""
        return self.optimizer.param_groups[self.param_groups[0]]["lr"]

    def step(self, kl: float | torch.Tensor) -> float:
        """Adapts the learning rate to the measured ``kl`` (averaged over the ranks if ``distributed``); returns the new value."""
        kl = float(all_reduce_mean(kl)) if self.distributed else float(kl)
        lr = self.lr
        if kl > 2.0 * self.target_kl:
            lr = max(self.min_lr, lr / self.factor)
        elif 0.0 < kl < 0.5 * self.target_kl:
            # rsl_rl's ``kl_mean > 0`` guard: without it every iteration's first
            # minibatch (KL exactly 0, the policy not yet updated) raised the lr x1.5.
            lr = min(self.max_lr, lr * self.factor)
        for i in self.param_groups:
            self.optimizer.param_groups[i]["lr"] = lr
        return lr

    def state_dict(self) -> dict[str, Any]:
        return {"target_kl": self.target_kl, "factor": self.factor, "min_lr": self.min_lr, "max_lr": self.max_lr}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key in ("target_kl", "factor", "min_lr", "max_lr"):
            setattr(self, key, state[key])
