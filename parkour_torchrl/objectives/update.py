"""One PPO iteration's optimisation: epochs over minibatches of a collected batch.

These functions are the body of the teacher recipe's loop, kept in the library so
that a user's own pipeline can reuse them with any loss that follows torchrl's
``loss_*`` convention.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule

from parkour_torchrl.objectives.adaptive_kl import AdaptiveKLLearningRate
from parkour_torchrl.objectives.ppo import total_loss
from parkour_torchrl.utils.metrics import mean_metrics


def minibatches(batch: TensorDictBase, num_minibatches: int, epochs: int = 1) -> Iterator[TensorDictBase]:
    """Shuffled minibatches of a flat batch, ``num_minibatches`` per epoch, each sample once per epoch.

    A fresh ``torch.randperm`` per epoch, split in equal parts (torch's global
    generator drives it, so seeding torch makes it repeat). This is what torchrl's
    ``SamplerWithoutReplacement`` does, without building a replay buffer (and its
    storage) for data that is used once.

    Args:
        batch: a TensorDict with one batch dimension (``data.reshape(-1)``).
        num_minibatches: minibatches per epoch; the batch size must be divisible by it.
        epochs: passes over the batch.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"x": torch.arange(8)}, [8])
        >>> mbs = list(minibatches(td, 4, epochs=2))
        >>> len(mbs), mbs[0].shape, sorted(torch.cat([m["x"] for m in mbs[:4]]).tolist()) == list(range(8))
        (8, torch.Size([2]), True)
    """
    if batch.batch_dims != 1:
        raise ValueError(f"batch must be flat (one batch dim), got batch_size {tuple(batch.batch_size)}")
    n = batch.shape[0]
    if num_minibatches < 1 or n % num_minibatches:
        raise ValueError(f"num_minibatches={num_minibatches} must be >= 1 and divide the batch size {n}")
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    size = n // num_minibatches
    for _ in range(epochs):
        perm = torch.randperm(n).to(batch.device if batch.device is not None else "cpu")
        for idx in perm.split(size):
            yield batch[idx]


def _gradient_step(
    loss: torch.Tensor, optimizer: torch.optim.Optimizer, params: list[torch.Tensor], max_grad_norm: float | None
) -> torch.Tensor:
    """Backward, gradient-norm clip (when ``max_grad_norm`` is set) and step; returns the pre-clip norm."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if max_grad_norm is not None:
        grad_norm = torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
    else:
        grad_norm = torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
    optimizer.step()
    return grad_norm


def ppo_update(
    batch: TensorDictBase,
    loss_module: LossModule,
    optimizer: torch.optim.Optimizer,
    *,
    epochs: int = 5,
    num_minibatches: int = 4,
    max_grad_norm: float | None = 1.0,
    kl_lr: AdaptiveKLLearningRate | None = None,
    kl_key: str = "kl",
) -> dict[str, float]:
    """PPO's optimisation of one collected batch (EP: 5 epochs x 4 minibatches).

    For each minibatch: the loss output (``loss_*`` entries summed by
    :func:`~parkour_torchrl.objectives.total_loss`), the adaptive learning rate
    step from the minibatch's ``kl`` (before the gradient step, as rsl_rl does),
    the backward pass, gradient-norm clipping over the optimizer's parameters and
    the optimizer step.

    Args:
        batch: the flat batch, with advantages already computed (e.g. by ``GAE``).
        loss_module: e.g. :class:`~parkour_torchrl.objectives.TeacherPPOLoss`.
        optimizer: the optimizer of the loss's parameters.
        epochs: passes over the batch.
        num_minibatches: minibatches per epoch.
        max_grad_norm: gradient-norm clip; ``None`` disables it.
        kl_lr: an :class:`AdaptiveKLLearningRate` (``None`` keeps the lr fixed).
        kl_key: the loss-output entry the adaptive lr reads.

    Returns:
        The mean over minibatches of every scalar loss output, plus ``loss_total``,
        ``grad_norm`` and ``lr``, and ``first_mean_ratio`` / ``first_max_ratio``,
        the importance ratios of the first minibatch (before any gradient step).
    """
    params = [p for group in optimizer.param_groups for p in group["params"]]
    stats = []
    first: dict[str, float] = {}
    for mb in minibatches(batch, num_minibatches, epochs):
        out = loss_module(mb)
        if not first:
            first = {f"first_{k}": float(out[k]) for k in ("mean_ratio", "max_ratio") if k in out.keys()}
        if kl_lr is not None:
            kl_lr.step(out.get(kl_key))
        loss = total_loss(out)
        grad_norm = _gradient_step(loss, optimizer, params, max_grad_norm)
        row = {k: v.detach() for k, v in out.items() if isinstance(k, str) and v.numel() == 1}
        row["loss_total"] = loss.detach()
        row["grad_norm"] = grad_norm.detach()
        stats.append(row)
    result = mean_metrics(stats)
    result["lr"] = optimizer.param_groups[0]["lr"]
    result.update(first)
    return result


def history_encoder_update(
    batch: TensorDictBase,
    history_loss: LossModule,
    optimizer: torch.optim.Optimizer,
    *,
    epochs: int = 5,
    num_minibatches: int = 4,
    max_grad_norm: float | None = 1.0,
) -> dict[str, float]:
    """The ROA history-encoder update over a batch (EP's ``update_dagger``, every 20 iterations).

    Like EP, it walks the batch with PPO's epochs and minibatches.

    Args:
        batch: the flat collected batch.
        history_loss: a :class:`~parkour_torchrl.objectives.HistoryEncoderLoss`.
        optimizer: the history encoder's own optimizer.
        epochs: passes over the batch.
        num_minibatches: minibatches per pass.
        max_grad_norm: gradient-norm clip; ``None`` disables it.

    Returns:
        ``{"loss_history": mean over minibatches}``.
    """
    params = [p for group in optimizer.param_groups for p in group["params"]]
    stats = []
    for mb in minibatches(batch, num_minibatches, epochs):
        loss = history_loss(mb)["loss_history"]
        _gradient_step(loss, optimizer, params, max_grad_norm)
        stats.append({"loss_history": loss.detach()})
    return mean_metrics(stats)
