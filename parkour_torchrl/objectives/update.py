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
from parkour_torchrl.utils.distributed import average_gradients, global_mean_std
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


def gradient_step(
    loss: torch.Tensor,
    optimizers: Sequence[torch.optim.Optimizer],
    max_grad_norm: float | None,
    *,
    distributed: bool = False,
) -> list[torch.Tensor]:
    """Backward once, then per optimizer: gradient-norm clip (when ``max_grad_norm`` is set) and step.

    With ``distributed``, every optimizer's gradients are averaged over the ranks of
    the ``torch.distributed`` job (one all-reduce,
    :func:`~parkour_torchrl.utils.distributed.average_gradients`) between the
    backward pass and the clip, so that each rank clips the same mean gradient and
    takes the same step: the parameters stay identical on every rank.

    Args:
        loss: the scalar to differentiate.
        optimizers: each clipped on its own parameters' norm, then stepped.
        max_grad_norm: the clip; ``None`` does not clip.
        distributed: average the gradients over the ranks first.

    Returns:
        Each optimizer's pre-clip gradient norm (of the averaged gradient, with ``distributed``).

    Examples:
        >>> import torch
        >>> w = torch.nn.Parameter(torch.tensor([3.0, 4.0]))
        >>> opt = torch.optim.SGD([w], lr=0.1)
        >>> [float(n) for n in gradient_step((w ** 2).sum() / 2, [opt], max_grad_norm=1.0)]
        [5.0]
        >>> [round(v, 4) for v in w.tolist()]  # the gradient (3, 4) clipped to norm 1, times lr 0.1
        [2.94, 3.92]
    """
    for optimizer in optimizers:
        optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if distributed:
        average_gradients(p for optimizer in optimizers for group in optimizer.param_groups for p in group["params"])
    norms = []
    for optimizer in optimizers:
        params = [p for group in optimizer.param_groups for p in group["params"]]
        if max_grad_norm is not None:
            norms.append(torch.nn.utils.clip_grad_norm_(params, max_grad_norm))
        else:
            norms.append(torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None]))
        optimizer.step()
    return norms


def normalize_advantage(batch: TensorDictBase, key: NestedKey = "advantage", eps: float = 1e-8, *,
                        distributed: bool = False) -> None:
    """Normalises ``batch[key]`` in place to zero mean and unit std over the whole batch.

    rsl_rl (EP's ``RolloutStorage.compute_returns``) normalises once over the
    collected batch; torchrl's ``ClipPPOLoss(normalize_advantage=True)`` would do it
    per minibatch, with a different mean and scale in each. With ``distributed`` the
    mean and std are those of every rank's batch together
    (:func:`~parkour_torchrl.utils.distributed.global_mean_std`), as one process on the
    concatenated batch would compute them (rsl_rl's multi-GPU runs normalise per GPU).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"advantage": torch.tensor([[1.0], [2.0], [3.0]])}, [3])
        >>> normalize_advantage(td); td["advantage"].squeeze(-1).tolist()
        [-1.0, 0.0, 1.0]
    """
    advantage = batch.get(key)
    if distributed:
        mean, std = global_mean_std(advantage)
        batch.set(key, (advantage - mean) / (std + eps))
        return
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
    distributed: bool = False,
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
        distributed: this rank's ``batch`` is its share of a ``torch.distributed`` job's:
            the advantages are normalised over all ranks' batches, the gradients
            averaged over the ranks before each clip (:func:`gradient_step`), and
            ``kl_lr`` must be built with ``distributed=True`` (the KL averaged over the
            ranks, one learning rate on all). Each rank draws its own minibatches of
            its own batch, so a step's gradient is that of the union of the ranks'
            minibatches, the mean of their losses. A loss that is not a mean over
            samples (the MoE's importance loss, a squared coefficient of variation over
            the minibatch) is balanced per rank's minibatch, as data-parallel MoE
            training does per device.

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
    if distributed and kl_lr is not None and not kl_lr.distributed:
        raise ValueError("ppo_update(distributed=True) needs AdaptiveKLLearningRate(..., distributed=True): "
                         "each rank would adapt its learning rate to its own KL and the ranks would drift apart")
    if advantage_key is not None:
        normalize_advantage(batch, advantage_key, distributed=distributed)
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
        norms = gradient_step(loss, optimizers, max_grad_norm, distributed=distributed)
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
    distributed: bool = False,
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
        distributed: average the gradients over the ``torch.distributed`` ranks before each clip.

    Returns:
        ``{"loss_history": mean over minibatches}``.
    """
    stats = []
    for mb in minibatches(_loss_inputs(batch, history_loss, None), num_minibatches, epochs):
        loss = history_loss(mb)["loss_history"]
        gradient_step(loss, [optimizer], max_grad_norm, distributed=distributed)
        stats.append({"loss_history": loss.detach()})
    return mean_metrics(stats)


def annealed_lr(lr: float, final_lr: float, iteration: int, total_iterations: int) -> float:
    """The learning rate of ``iteration`` on a line from ``lr`` (iteration 0) to ``final_lr`` (the last).

    CleanRL's and TorchRL's sota PPO ``anneal_lr``, with a floor: a function of the
    iteration alone, so a resumed run continues the line with no scheduler state to save.

    Args:
        lr: the learning rate of the first iteration.
        final_lr: the learning rate of iteration ``total_iterations - 1``.
        iteration: the iteration about to update (0-based).
        total_iterations: the run's ``algo.max_iterations``.

    Examples:
        >>> [round(annealed_lr(3e-4, 3e-5, it, 4), 8) for it in (0, 3, 10)]
        [0.0003, 3e-05, 3e-05]
        >>> round(annealed_lr(3e-4, 0.0, 1, 3), 6)
        0.00015
    """
    if total_iterations < 1:
        raise ValueError(f"total_iterations must be >= 1, got {total_iterations}")
    frac = min(1.0, iteration / max(1, total_iterations - 1))
    return lr + (final_lr - lr) * frac
