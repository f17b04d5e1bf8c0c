"""Training on several processes launched by ``torchrun``, on ``torch.distributed``.

    torchrun --nproc_per_node=2 recipes/ppo_teacher.py model=moe            # one node, 2 ranks
    torchrun --nnodes=2 --nproc_per_node=8 --rdzv_backend=c10d --rdzv_endpoint=<host>:29500 \\
        recipes/ppo_teacher.py model=moe env=paper device=cuda              # on each of 2 nodes

Every rank builds its own ``ParkourEnv`` of ``env.num_envs`` envs (the setting is
**per rank**: the run steps ``world_size * env.num_envs`` envs, as rsl_rl's and Isaac
Lab's multi-GPU runs do), from its own seeds (:func:`rank_seed`), collects its own batch
and computes its own loss; the gradients are averaged across ranks before they are
clipped, so every rank takes the same optimizer step and the parameters stay
identical. This is an all-reduce of the gradients (:func:`average_gradients`, as
rsl_rl's ``PPO.reduce_parameters``), not ``DistributedDataParallel``: the PPO update
runs one backward pass for several optimizers (actor-critic, velocity estimator),
each clipped on its own norm, through loss modules that call the networks'
submodules directly (DDP averages only what passes through its wrapper's forward),
and the MoE leaves experts without a gradient on some ranks and not on others
(DDP's ``find_unused_parameters`` would search the graph every step). One flat
all-reduce per minibatch after the backward pass does the same averaging.

A launch without ``torchrun`` (or with one process) builds no process group, and the
recipes run exactly as before: :class:`DistributedContext` ``()`` is the single
process, and every helper here is a no-op for it.

The backend is NCCL on CUDA and gloo on the CPU; ``device=cuda`` binds each rank to
its ``LOCAL_RANK`` GPU. A collective that waits for a rank that died or stalled gives
up after ``distributed.timeout_s`` and raises :class:`DistributedError`, whose message
says so (torchrun then stops the other ranks and reports the failed one).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, Callable

import torch
import torch.distributed as dist

from parkour_torchrl.errors import ConfigError

__all__ = [
    "DEFAULT_TIMEOUT_S",
    "RANK_SEED_STRIDE",
    "DistributedContext",
    "DistributedError",
    "all_reduce_mean",
    "average_gradients",
    "broadcast_module",
    "broadcast_object",
    "destroy_distributed",
    "gather_objects",
    "global_mean_std",
    "init_distributed",
    "main_rank_decides",
    "on_main_rank",
    "parameter_spread",
    "rank_seed",
    "reduce_metrics",
    "world_size_from_env",
]

#: Seconds a collective waits for the other ranks before the job ends with :class:`DistributedError`.
DEFAULT_TIMEOUT_S: float = 600.0
#: Distance between the seeds of consecutive ranks: a ``ParkourEnv`` seeded ``s`` also uses
#: ``s + 1`` (step draws) and ``s + 2`` (camera), so neighbouring ranks must be further apart.
RANK_SEED_STRIDE: int = 1000


class DistributedError(RuntimeError):
    """A collective failed: another rank died, or stalled past the timeout."""


@dataclass(frozen=True)
class DistributedContext:
    """Where this process stands in a ``torchrun`` job; ``DistributedContext()`` is a single process.

    Examples:
        >>> ctx = DistributedContext()
        >>> ctx.enabled, ctx.is_main, ctx.rank, ctx.world_size
        (False, True, 0, 1)
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None

    @property
    def enabled(self) -> bool:
        """Whether there are other ranks to agree with."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the one that logs, plots and writes checkpoints."""
        return self.rank == 0


def world_size_from_env() -> int:
    """``WORLD_SIZE`` as torchrun sets it; 1 without torchrun.

    Examples:
        >>> import os
        >>> world_size_from_env() if "WORLD_SIZE" not in os.environ else 1
        1
    """
    return int(os.environ.get("WORLD_SIZE", "1"))


def rank_seed(seed: int, rank: int) -> int:
    """Rank ``rank``'s seed for a run seeded ``seed``: rank 0 keeps ``seed`` (a one-process run is unchanged).

    Examples:
        >>> rank_seed(7, 0), rank_seed(7, 1), rank_seed(7, 3)
        (7, 1007, 3007)
    """
    return int(seed) + RANK_SEED_STRIDE * int(rank)


def init_distributed(device: torch.device, timeout_s: float = DEFAULT_TIMEOUT_S
                     ) -> tuple[DistributedContext, torch.device]:
    """Joins the ``torchrun`` job this process belongs to; returns its context and its device.

    Without ``torchrun`` (``WORLD_SIZE`` unset or 1) nothing is initialised and
    ``device`` comes back unchanged. Otherwise the default process group is built from
    torchrun's environment (``env://``): NCCL when ``device`` is CUDA, after binding
    this rank to GPU ``LOCAL_RANK``, gloo on the CPU.

    Args:
        device: the recipe's device (``cpu``, or ``cuda`` without an index under torchrun).
        timeout_s: how long a collective waits for the others before it fails.

    Raises:
        ConfigError: for a CUDA index under torchrun (each rank takes its ``LOCAL_RANK``
            GPU), more local ranks than GPUs, or a timeout that is not positive.

    Examples:
        >>> import torch
        >>> ctx, device = init_distributed(torch.device("cpu"))  # no torchrun here
        >>> ctx.enabled, device
        (False, device(type='cpu'))
    """
    if not (isinstance(timeout_s, (int, float)) and timeout_s > 0):
        raise ConfigError(f"distributed.timeout_s must be a number of seconds > 0, got {timeout_s!r}")
    world_size = world_size_from_env()
    if world_size <= 1:
        return DistributedContext(), device
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        if device.index is not None:
            raise ConfigError(f"device={device} under torchrun: use device=cuda, each rank takes GPU LOCAL_RANK")
        count = torch.cuda.device_count()
        if local_rank >= count:
            raise ConfigError(f"LOCAL_RANK={local_rank} but this node has {count} CUDA device(s); "
                              f"use --nproc_per_node={count} or fewer")
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
        backend = "nccl"
    else:
        backend = "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend, timeout=timedelta(seconds=float(timeout_s)),
                                device_id=device if backend == "nccl" else None)
    return DistributedContext(rank, world_size, local_rank, backend), device


def destroy_distributed(ctx: DistributedContext) -> None:
    """Leaves the process group ``ctx`` joined (nothing for a single process)."""
    if ctx.enabled and dist.is_initialized():
        dist.destroy_process_group()


def _collective(what: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    # Gloo raises on a peer's closed socket or on the timeout, NCCL's watchdog on the
    # timeout: both as RuntimeError subclasses whose text names sockets and stores, not
    # what happened, hence one line that does.
    try:
        return fn(*args, **kwargs)
    except RuntimeError as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise DistributedError(
            f"rank {dist.get_rank()} of {dist.get_world_size()}: {what} failed ({reason}); another rank died or "
            f"stalled past distributed.timeout_s, see its output"
        ) from err


def _enabled() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _comm_device(device: torch.device) -> torch.device:
    # NCCL reduces CUDA tensors only; gloo takes CPU (and CUDA) tensors.
    if dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return device


def broadcast_module(module: torch.nn.Module, src: int = 0) -> None:
    """Copies rank ``src``'s parameters and buffers into ``module`` on every rank (no-op alone).

    Models built from the same seed already agree; this makes it so whatever their
    construction drew (as DDP does when it wraps a module).
    """
    if not _enabled():
        return
    for tensor in [*module.parameters(), *module.buffers()]:
        with torch.no_grad():
            staged = tensor.detach().to(_comm_device(tensor.device))
            _collective("broadcast of the parameters", dist.broadcast, staged, src)
            tensor.copy_(staged)


def average_gradients(parameters: Iterable[torch.nn.Parameter]) -> None:
    """Replaces each gradient by its mean over the ranks (no-op alone); call between backward and clip.

    A parameter without a gradient on some ranks (an MoE expert no token chose there)
    counts as zero on those; one without a gradient on every rank keeps none, as in a
    single process. All gradients travel in one flat all-reduce per dtype (rsl_rl's
    ``PPO.reduce_parameters``), not one per tensor.
    """
    if not _enabled():
        return
    params = list(parameters)
    if not params:
        return
    world = dist.get_world_size()
    device = params[0].device
    comm = _comm_device(device)
    has_grad = torch.tensor([p.grad is not None for p in params], dtype=torch.float32, device=comm)
    _collective("all-reduce of which parameters have gradients", dist.all_reduce, has_grad)
    used = [p for p, flag in zip(params, has_grad.tolist()) if flag > 0]
    by_dtype: dict[torch.dtype, list[torch.nn.Parameter]] = {}
    for p in used:
        by_dtype.setdefault(p.dtype, []).append(p)
    for group in by_dtype.values():
        flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1).to(comm)
                          for p in group])
        _collective("all-reduce of the gradients", dist.all_reduce, flat)
        flat /= world
        for p, g in zip(group, flat.split([p.numel() for p in group])):
            p.grad = g.view_as(p).to(p.device)


def all_reduce_mean(value: torch.Tensor | float) -> torch.Tensor:
    """The mean of ``value`` over the ranks, as a tensor (``value`` itself alone).

    Examples:
        >>> float(all_reduce_mean(0.25))  # a single process
        0.25
    """
    tensor = value.detach() if isinstance(value, torch.Tensor) else torch.tensor(float(value))
    if not _enabled():
        return tensor
    staged = tensor.to(_comm_device(tensor.device), torch.float64).clone()
    _collective("all-reduce of a mean", dist.all_reduce, staged)
    return (staged / dist.get_world_size()).to(tensor.device, tensor.dtype)


def global_mean_std(values: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and (unbiased) std of ``values`` over every rank's elements, as of their concatenation.

    Two all-reduces in float64: the sum and count, then the squared deviations from the
    global mean (as ``torch.std`` computes it, not the cancellation-prone sum of squares).

    Examples:
        >>> import torch
        >>> mean, std = global_mean_std(torch.tensor([1.0, 2.0, 3.0]))  # a single process
        >>> float(mean), float(std)
        (2.0, 1.0)
    """
    if not _enabled():
        return values.mean(), values.std()
    comm = _comm_device(values.device)
    x = values.detach().to(comm, torch.float64)
    totals = torch.stack((x.sum(), torch.tensor(float(x.numel()), dtype=torch.float64, device=comm)))
    _collective("all-reduce of the advantage mean", dist.all_reduce, totals)
    mean = totals[0] / totals[1]
    squares = ((x - mean) ** 2).sum()
    _collective("all-reduce of the advantage std", dist.all_reduce, squares)
    std = (squares / (totals[1] - 1)).sqrt()
    return mean.to(values.device, values.dtype), std.to(values.device, values.dtype)


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """Rank ``src``'s ``obj`` on every rank (picklable objects; ``obj`` itself alone)."""
    if not _enabled():
        return obj
    box = [obj]
    _collective("broadcast of an object", dist.broadcast_object_list, box, src)
    return box[0]


def gather_objects(obj: Any, dst: int = 0) -> list[Any] | None:
    """Every rank's ``obj`` in rank order on rank ``dst`` (``None`` on the others; ``[obj]`` alone)."""
    if not _enabled():
        return [obj]
    out: list[Any] | None = [None] * dist.get_world_size() if dist.get_rank() == dst else None
    _collective("gather of the ranks' states", dist.gather_object, obj, out, dst)
    return out


def on_main_rank(fn: Callable[[], Any]) -> Any:
    """``fn()`` run on rank 0 alone, its result on every rank; its :class:`ConfigError` raised on every rank.

    For what only rank 0 may do (ready the run folder, pick the newest teacher): the
    other ranks wait for it, and a refusal stops them all with the same message
    instead of leaving them waiting at the next collective.

    Examples:
        >>> on_main_rank(lambda: "done")  # a single process
        'done'
    """
    if not _enabled():
        return fn()
    result, error = None, None
    if dist.get_rank() == 0:
        try:
            result = fn()
        except ConfigError as err:
            error = err
    result, error = broadcast_object((result, error))
    if error is not None:
        raise error
    return result


def main_rank_decides(flag: bool) -> bool:
    """Rank 0's ``flag`` on every rank: for decisions read off a rank's own clock (``algo.max_minutes``).

    Ranks that stopped at different iterations would wait for each other forever.
    """
    return bool(broadcast_object(bool(flag)))


#: How :func:`reduce_metrics` combines a metric over ranks, by key; anything else is averaged.
SUMMED_METRICS: tuple[str, ...] = ("episode/count", "time/steps_per_s", "time/collect_steps_per_s")
MAXIMUM_METRICS: tuple[str, ...] = ("terrain/max_level",)
#: Metrics averaged over the ranks weighted by another (a mean over episodes, by their count).
WEIGHTED_METRICS: dict[str, str] = {"episode/return": "episode/count", "episode/length": "episode/count"}


def reduce_metrics(
    metrics: Mapping[str, float],
    *,
    summed: Sequence[str] = SUMMED_METRICS,
    maximum: Sequence[str] = MAXIMUM_METRICS,
    weighted: Mapping[str, str] = WEIGHTED_METRICS,
) -> dict[str, float]:
    """One iteration's metrics over every rank, on every rank (``metrics`` itself alone).

    Means over a rank's envs are averaged over the ranks (each has the same number of
    envs, so this is the mean over all envs), counts and throughputs are summed, maxima
    maximised, and per-episode means weighted by each rank's episode count. A metric
    only some ranks have (no episode ended on the others) is combined over those.

    Examples:
        >>> reduce_metrics({"rollout/reward": 0.5, "episode/count": 3.0})  # a single process
        {'rollout/reward': 0.5, 'episode/count': 3.0}
    """
    if not _enabled():
        return dict(metrics)
    ranks: list[dict[str, float]] = [None] * dist.get_world_size()  # type: ignore[list-item]
    _collective("all-gather of the metrics", dist.all_gather_object, ranks, dict(metrics))
    keys = list(dict.fromkeys(k for row in ranks for k in row))
    out: dict[str, float] = {}
    for key in keys:
        values = [row[key] for row in ranks if key in row]
        if key in summed:
            out[key] = float(sum(values))
        elif key in maximum:
            out[key] = float(max(values))
        elif key in weighted:
            weights = [row.get(weighted[key], 0.0) for row in ranks if key in row]
            total = sum(weights)
            out[key] = float(sum(v * w for v, w in zip(values, weights)) / total) if total else float(
                sum(values) / len(values))
        else:
            out[key] = float(sum(values) / len(values))
    return out


def parameter_spread(module: torch.nn.Module) -> float:
    """The largest ``|p - p_rank0|`` over ``module``'s parameters and ranks (0.0 alone): 0 when all agree."""
    if not _enabled():
        return 0.0
    worst = torch.zeros((), dtype=torch.float64)
    for p in module.parameters():
        reference = p.detach().to(_comm_device(p.device)).clone()
        _collective("broadcast of the parameters", dist.broadcast, reference, 0)
        worst = torch.maximum(worst, (p.detach().to(reference.device) - reference).abs().max().double().cpu())
    worst = worst.to(_comm_device(torch.device("cpu")))
    _collective("all-reduce of the parameter spread", dist.all_reduce, worst, dist.ReduceOp.MAX)
    return float(worst)
