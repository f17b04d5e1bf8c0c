"""One PPO iteration's optimisation: epochs over minibatches of a collected batch.

These functions are the body of the teacher recipe's loop, kept in the library so
that a user's own pipeline can reuse them with any loss that follows torchrl's
``loss_*`` convention.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from parkour_torchrl.objectives.adaptive_kl import AdaptiveKLLearningRate
from parkour_torchrl.objectives.ppo import total_loss
from parkour_torchrl.utils.metrics import mean_metrics


def minibatches(batch: TensorDictBase, num_minibatches: int, epochs: int = 1) -> Iterator[TensorDictBase]:
    """Shuffled minibatches of a flat batch, ``num_minibatches`` per epoch, each sample once per epoch.

    A fresh ``torch.randperm`` per epoch, split in equal parts (torch's global
    generator drives it, so seeding torch makes it repeat). This is what torchrl's
    ``SamplerWithoutReplacement`` does, without building a replay buffer (and its
    storage) for data that is used once. Every entry of ``batch`` is gathered for
    every minibatch: pass only the entries the loss reads (``batch.select(...)``).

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
            # index_select per entry, not ``batch[idx]``: the latter is advanced indexing
            # (aten::index), 5x slower on CPU for the same rows (measured on the teacher's
            # minibatch of 768 of 3072 rows: 0.6 ms against 3.0 ms), the same values.
            yield batch.apply(lambda t: t.index_select(0, idx), batch_size=[idx.numel()])


def _loss_inputs(batch: TensorDictBase, loss_module: torch.nn.Module,
                 keys: Sequence[NestedKey] | None) -> TensorDictBase:
    """The entries of ``batch`` that the loss reads: ``keys``, else the loss's ``minibatch_keys``, else all."""
    if keys is None:
        keys = getattr(loss_module, "minibatch_keys", None)
    if keys is None:
        return batch
    # The collected batch also holds the next observations and every intermediate
    # output of the policy, ~3x the bytes that the teacher's loss reads, and every
    # minibatch would gather them all (measured: 10.4 ms of 13 ms of indexing per minibatch).
    return batch.select(*keys, strict=True)


def _gradient_step(
    loss: torch.Tensor,
    optimizers: Sequence[torch.optim.Optimizer],
    max_grad_norm: float | None,
) -> list[torch.Tensor]:
    """Backward once, then per optimizer: gradient-norm clip (when ``max_grad_norm`` is set) and step.

    Returns each optimizer's pre-clip gradient norm.
    """
    for optimizer in optimizers:
        optimizer.zero_grad(set_to_none=True)
    loss.backward()
    norms = []
    for optimizer in optimizers:
        params = [p for group in optimizer.param_groups for p in group["params"]]
        if max_grad_norm is not None:
            norms.append(torch.nn.utils.clip_grad_norm_(params, max_grad_norm))
        else:
            norms.append(torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None]))
        optimizer.step()
    return norms


def normalize_advantage(batch: TensorDictBase, key: NestedKey = "advantage", eps: float = 1e-8) -> None:
    """Normalises ``batch[key]`` in place to zero mean and unit std over the whole batch.

    rsl_rl (EP's ``RolloutStorage.compute_returns``) normalises once over the
    collected batch; torchrl's ``ClipPPOLoss(normalize_advantage=True)`` would do it
    per minibatch, with a different mean and scale in each.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"advantage": torch.tensor([[1.0], [2.0], [3.0]])}, [3])
        >>> normalize_advantage(td); td["advantage"].squeeze(-1).tolist()
        [-1.0, 0.0, 1.0]
    """
    advantage = batch.get(key)
    batch.set(key, (advantage - advantage.mean()) / (advantage.std() + eps))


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
    extra_optimizers: Mapping[str, torch.optim.Optimizer] | None = None,
    advantage_key: NestedKey | None = "advantage",
    keys: Sequence[NestedKey] | None = None,
) -> dict[str, float]:
    """PPO's optimisation of one collected batch (EP: 5 epochs x 4 minibatches).

    First the advantages are normalised over the whole batch
    (:func:`normalize_advantage`, as rsl_rl does). Then, for each minibatch: the
    loss output (``loss_*`` entries summed by
    :func:`~parkour_torchrl.objectives.total_loss`), the adaptive learning rate step
    from the minibatch's ``kl`` (before the gradient step, as rsl_rl does), one
    backward pass, and for ``optimizer`` and each of ``extra_optimizers`` its own
    gradient-norm clip and step. EP's rsl_rl clips the actor-critic's parameters
    (actor, encoders and critic) as one norm and the velocity estimator, which has its
    own Adam, on its own (``PPO.update``): pass the estimator's optimizer in
    ``extra_optimizers``.

    Args:
        batch: the flat batch, with advantages already computed (e.g. by ``GAE``).
        loss_module: e.g. :class:`~parkour_torchrl.objectives.TeacherPPOLoss`.
        optimizer: the optimizer of the actor-critic's parameters (the one ``kl_lr`` adapts).
        epochs: passes over the batch.
        num_minibatches: minibatches per epoch.
        max_grad_norm: gradient-norm clip, applied per optimizer; ``None`` disables it.
        kl_lr: an :class:`AdaptiveKLLearningRate` (``None`` keeps the lr fixed).
        kl_key: the loss-output entry the adaptive lr reads.
        extra_optimizers: name -> optimizer of parameters trained by other terms of the
            same loss (the velocity estimator), clipped and stepped separately.
        advantage_key: the entry normalised over the batch; ``None`` leaves it as it is
            (for a loss that normalises per minibatch itself).
        keys: the entries the loss reads; only these are gathered per minibatch.
            ``None`` takes the loss module's ``minibatch_keys`` when it has them (as
            :class:`~parkour_torchrl.objectives.TeacherPPOLoss` does), else every entry.

    Returns:
        The mean over minibatches of every scalar loss output, plus ``loss_total``,
        ``grad_norm`` (the actor-critic's, before clipping), ``grad_norm_<name>`` for
        each extra optimizer, ``clipped`` (the fraction of minibatches whose
        actor-critic norm was clipped) and ``lr``, and ``first_mean_ratio`` /
        ``first_max_ratio``, the importance ratios of the first minibatch (before any
        gradient step).
    """
    extra = dict(extra_optimizers or {})
    optimizers = [optimizer, *extra.values()]
    if advantage_key is not None:
        normalize_advantage(batch, advantage_key)
    batch = _loss_inputs(batch, loss_module, keys)
    # Every figure stays a tensor until the end: one host read per update instead of
    # one per figure and minibatch, which on a GPU would each wait for the device.
    stats: list[dict[str, torch.Tensor]] = []
    first: dict[str, torch.Tensor] = {}
    for mb in minibatches(batch, num_minibatches, epochs):
        out = loss_module(mb)
        if not stats:
            first = {f"first_{k}": out.get(k).detach() for k in ("mean_ratio", "max_ratio") if k in out.keys()}
        if kl_lr is not None:
            # The one host read per minibatch that remains: the learning rate of this
            # very step depends on this minibatch's KL (rsl_rl reads it the same way).
            kl_lr.step(out.get(kl_key))
        loss = total_loss(out)
        norms = _gradient_step(loss, optimizers, max_grad_norm)
        row = {k: v.detach() for k, v in out.items() if isinstance(k, str) and v.numel() == 1}
        row["loss_total"] = loss.detach()
        row["grad_norm"] = norms[0].detach()
        row["clipped"] = (
            (norms[0].detach() > max_grad_norm).to(loss.dtype) if max_grad_norm is not None
            else loss.new_zeros(())
        )
        for name, norm in zip(extra, norms[1:]):
            row[f"grad_norm_{name}"] = norm.detach()
        stats.append(row)
    result = mean_metrics(stats)
    result["lr"] = optimizer.param_groups[0]["lr"]
    if first:
        result.update(zip(first, torch.stack(list(first.values())).tolist()))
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
    stats = []
    for mb in minibatches(_loss_inputs(batch, history_loss, None), num_minibatches, epochs):
        loss = history_loss(mb)["loss_history"]
        _gradient_step(loss, [optimizer], max_grad_norm)
        stats.append({"loss_history": loss.detach()})
    return mean_metrics(stats)
