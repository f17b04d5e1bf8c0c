"""What a recipe does in and around each iteration of its training loop: checks, checkpoints, budget, stop report.

* :func:`claims_run_dir`: the run folder is the run's while it trains (one run per
  folder, :mod:`~parkour_torchrl.utils.run_folder`).
* :func:`check_finite_training`: a non-finite loss or gradient stops the run before its
  weights are saved; :func:`save_iteration_checkpoint` never writes non-finite weights.
* :func:`time_budget_spent` (``algo.max_minutes``) and :func:`stop_report` (the line that
  says what ``last.pt`` holds and how to continue a stopped run).
* under ``torchrun`` (alone, these do what one process needs): :func:`reduce_over_ranks`
  (the logged figures of every rank's envs) and :func:`save_on_main_rank` (every rank's
  state in rank 0's checkpoint).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import NonFiniteTrainingError
from parkour_torchrl.utils.checkpoint import make_training_checkpoint, rank_state, save_checkpoint
from parkour_torchrl.utils.distributed import DistributedContext, gather_objects, parameter_spread, reduce_metrics
from parkour_torchrl.utils.run_folder import claimed_run_dir

__all__ = [
    "check_finite_training",
    "claims_run_dir",
    "reduce_over_ranks",
    "save_iteration_checkpoint",
    "save_on_main_rank",
    "stop_report",
    "time_budget_left",
    "time_budget_spent",
]

#: checkpoint folder -> the iteration its last.pt holds, as this process saved it (for :func:`stop_report`);
#: None for the folder of a run (:func:`claims_run_dir`) that saved nothing yet.
_LAST_SAVED: dict[Path, int | None] = {}


def _first_non_finite(state: Mapping[str, Any]) -> str | None:
    import torch

    names = [name for name, value in state.items() if isinstance(value, torch.Tensor) and value.is_floating_point()]
    if not names:
        return None
    # one flag per tensor, read back once (a read per tensor would wait for the GPU each time)
    finite = torch.stack([torch.isfinite(state[name]).all().cpu() for name in names])
    return None if bool(finite.all()) else names[int((~finite).nonzero()[0])]


def save_iteration_checkpoint(payload: Mapping[str, Any], checkpoint_dir: Path, iteration: int, every: int) -> None:
    """``last.pt`` after every iteration, and ``iter_<n>.pt`` every ``every`` iterations (both atomic).

    Raises:
        NonFiniteTrainingError: the model's weights hold a NaN or an infinity; nothing is
            written, so ``last.pt`` keeps the last finite iteration.
    """
    bad = _first_non_finite(payload.get("model") or {})
    if bad is not None:
        raise NonFiniteTrainingError(
            f"training stopped at iteration {iteration}: weight {bad} is NaN or infinite, not saved "
            f"({checkpoint_dir / 'last.pt'} keeps the last finite iteration)")
    save_checkpoint(payload, checkpoint_dir / "last.pt")
    _LAST_SAVED[Path(checkpoint_dir).resolve()] = int(iteration)
    if (iteration + 1) % every == 0:
        save_checkpoint(payload, checkpoint_dir / f"iter_{iteration + 1:06d}.pt")


def claims_run_dir(train: Callable[[Any, Any], Any]) -> Callable[[Any, Any], Any]:
    """Decorates a recipe's ``train(cfg, run_dir)``: the run folder is claimed for the run
    (:func:`~parkour_torchrl.utils.run_folder.claimed_run_dir`: a folder holding another run, or in
    use, is refused; bad input leaves nothing of the launch there) and released when it ends."""
    import functools

    @functools.wraps(train)
    def wrapper(cfg: Any, run_dir: Any) -> Any:
        with claimed_run_dir(run_dir, cfg.get("resume")):
            _LAST_SAVED[(Path(run_dir) / "checkpoints").resolve()] = None  # nothing saved by this run yet
            return train(cfg, run_dir)

    return wrapper


def check_finite_training(metrics: Mapping[str, Any], iteration: int) -> None:
    """Stops a run whose iteration trained on a non-finite loss or gradient (any ``train/*`` figure NaN or infinite).

    Called on the iteration's figures before they are logged or the iteration is saved
    (under ``torchrun``, on the figures reduced over the ranks, so that every rank stops
    together): the weights that step produced are never written over the last good
    checkpoint.

    Raises:
        NonFiniteTrainingError: naming the first non-finite figure.

    Examples:
        >>> check_finite_training({"train/loss_action": 0.5}, 3)
        >>> check_finite_training({"train/loss_action": float("nan"), "train/grad_norm": float("inf")}, 3)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.NonFiniteTrainingError: training stopped at iteration 3: train/loss_action is nan (and 1 more train/ figure non-finite); the iteration is not saved, last.pt keeps iteration 2; a NaN input or a learning rate too high (algo.lr) are the usual causes
    """
    bad = [key for key, value in metrics.items()
           if key.startswith("train/") and isinstance(value, (int, float)) and not math.isfinite(value)]
    if not bad:
        return
    more = f" (and {len(bad) - 1} more train/ figure{'s' if len(bad) > 2 else ''} non-finite)" if len(bad) > 1 else ""
    kept = f"last.pt keeps iteration {iteration - 1}" if iteration > 0 else "no checkpoint was written"
    raise NonFiniteTrainingError(
        f"training stopped at iteration {iteration}: {bad[0]} is {metrics[bad[0]]}{more}; the iteration is not "
        f"saved, {kept}; a NaN input or a learning rate too high (algo.lr) are the usual causes")


def time_budget_spent(start: float, max_minutes: float | None) -> bool:
    """Whether ``max_minutes`` (None: no budget) have passed since ``start`` (``time.perf_counter()``)."""
    return max_minutes is not None and time.perf_counter() - start >= 60 * max_minutes


def time_budget_left(start: float, max_minutes: float | None) -> dict[str, str]:
    """The progress bar's ``left`` field under ``algo.max_minutes`` (``{}`` without a budget).

    A budgeted run's bar counts toward ``algo.max_iterations``, which a time budget usually
    ends long before: this says when the run will actually stop.

    Examples:
        >>> import time
        >>> time_budget_left(time.perf_counter(), 75), time_budget_left(0.0, None)
        ({'left': '75.0 min'}, {})
    """
    if max_minutes is None:
        return {}
    left = max(60 * max_minutes - (time.perf_counter() - start), 0.0) / 60
    return {"left": f"{left:.1f} min"}


def stop_report(recipe: str, stopped: str, *, completed: int, this_run: int, checkpoint_dir: Path,
                run_dir: Path, max_minutes: float | None = None, world_size: int = 1) -> str | None:
    """The line a recipe prints when a run stopped early, with the command that continues it.

    Args:
        recipe: the recipe's file stem (``ppo_teacher``, ``student``).
        stopped: ``"interrupted"``, ``"time_limit"``, or anything else (no line).
        completed: iterations completed in all, resumed ones included.
        this_run: iterations completed by this run.
        max_minutes: the run's ``algo.max_minutes``.
        world_size: the ranks of a ``torchrun`` job: its checkpoint resumes on as many.
    """
    launcher = "python" if world_size <= 1 else f"torchrun <the same launch options: {world_size} ranks>"
    resume = f"continue with: {launcher} recipes/{recipe}.py resume={checkpoint_dir / 'last.pt'}"
    if stopped == "time_limit":
        return (f"algo.max_minutes={max_minutes} reached after iteration {completed - 1} ({this_run} this run); "
                f"{resume}")
    if stopped == "interrupted":
        # What was saved, not what was trained: an interrupt between an iteration's figures
        # and its save leaves last.pt at the iteration before.
        key, before = Path(checkpoint_dir).resolve(), completed - this_run - 1
        if key in _LAST_SAVED:  # a run of claims_run_dir: this process's saves are known
            saved = _LAST_SAVED[key] if _LAST_SAVED[key] is not None else (before if before >= 0 else None)
        else:
            saved = completed - 1 if completed > 0 else None
        where = f"last.pt holds iteration {saved}; {resume}" if saved is not None else \
            "no iteration completed, no checkpoint written"
        return f"interrupted: {where} (plot: {run_dir / 'learning_curves.png'})"
    return None


def reduce_over_ranks(metrics: dict[str, float], model: Any, ctx: DistributedContext, iteration: int,
                      verify_every: int | None) -> dict[str, float]:
    """An iteration's logged figures over every rank's envs (means averaged, counts and steps/s summed,
    :func:`~parkour_torchrl.utils.distributed.reduce_metrics`), with ``dist/parameter_spread`` of
    ``model`` every ``verify_every`` iterations; ``metrics`` as they are in a single process."""
    if not ctx.enabled:
        return metrics
    metrics = reduce_metrics(metrics)
    if verify_every and (iteration + 1) % verify_every == 0:
        metrics["dist/parameter_spread"] = parameter_spread(model)
    return metrics


def save_on_main_rank(ctx: DistributedContext, env: Any, iteration: int, checkpoint_dir: Path, every: int,
                      **checkpoint: Any) -> None:
    """The iteration's checkpoint (:func:`save_iteration_checkpoint`), written by rank 0 with every rank's
    own random and env state (:func:`~parkour_torchrl.utils.checkpoint.rank_state`) gathered into it.

    ``checkpoint`` are the other arguments of
    :func:`~parkour_torchrl.utils.checkpoint.make_training_checkpoint` (model, optimizers, config, extra).
    """
    ranks = gather_objects(rank_state(env)) if ctx.enabled else None  # on rank 0; None elsewhere
    if ctx.is_main:
        payload = make_training_checkpoint(iteration=iteration, env=env, ranks=ranks, **checkpoint)
        save_iteration_checkpoint(payload, checkpoint_dir, iteration, every)
