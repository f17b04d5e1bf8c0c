"""What a recipe does around its training loop: resume, run folders and one-line errors.

Both recipes share these, so that ``resume=<checkpoint>`` and bad input behave the
same in each:

* :func:`resume_config`: the checkpoint's configuration, with the command line's
  overrides on top.
* :func:`register_resolvers`: the ``resume_run_dir`` resolver that the recipes' Hydra
  configs use to continue a resumed run in its own run folder.
* :func:`prepare_run_dir`: refuses to overwrite newer checkpoints, trims or copies the
  CSV so that it continues without gaps or duplicated rows.
* :func:`exit_on_config_error`: a :class:`~parkour_torchrl.errors.ConfigError` becomes
  one line on stderr and exit status 2; other exceptions keep their traceback. In a
  Hydra multirun the recipes' ``main`` (:func:`~parkour_torchrl.utils.hydra_app.sweep_job`)
  makes that the end of the job, not of the sweep.
* before a run: :func:`claims_run_dir` (one run per folder,
  :mod:`~parkour_torchrl.utils.run_folder`) and :func:`check_resume_checkpoint` (a resume
  that cannot continue as configured, in one line naming the setting); after the restore,
  :func:`apply_changed_learning_rates` (a learning rate the command line changed reaches
  its optimizer).
* the loop's bookkeeping: :func:`resume_is_complete`, :func:`check_finite_training` (a
  non-finite loss or gradient stops the run before its weights are saved),
  :func:`save_iteration_checkpoint` (never non-finite weights),
  :func:`time_budget_spent` (``algo.max_minutes``), :func:`stop_report` (the line that
  says what ``last.pt`` holds and how to continue a stopped run) and :func:`run_recipe`
  (a recipe's Hydra main; SIGTERM stops it as Ctrl-C does, :mod:`~parkour_torchrl.utils.signals`).
* under ``torchrun`` (alone, these do what one process needs): :func:`resume_on_ranks`
  (each rank's share of a checkpoint, the run folder prepared once),
  :func:`reduce_over_ranks` (the logged figures of every rank's envs) and
  :func:`save_on_main_rank` (every rank's state in rank 0's checkpoint);
  :func:`hydra_overrides_for_rank` keeps the ranks other than 0
  from creating run folders of their own, and :func:`run_recipe` turns a failed
  collective (:class:`~parkour_torchrl.utils.distributed.DistributedError`) into one line
  and exit status 1.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import CheckpointError, ConfigError, NonFiniteTrainingError, RunStoppedError
from parkour_torchrl.utils.checkpoint import (
    checkpoint_for_rank,
    load_checkpoint,
    make_training_checkpoint,
    rank_state,
    save_checkpoint,
)
from parkour_torchrl.utils.config import MISSING, config_for_resume, lookup, run_dir_of_checkpoint
from parkour_torchrl.utils.distributed import (
    DistributedContext,
    DistributedError,
    gather_objects,
    on_main_rank,
    parameter_spread,
    reduce_metrics,
)
from parkour_torchrl.utils.hydra_app import report_error
from parkour_torchrl.utils.loggers import csv_scalars_dir, keep_scalars_through
from parkour_torchrl.utils.run_folder import claim_run_dir, claimed_run_dir, release_run_dir, unique_run_dir
from parkour_torchrl.utils.signals import interrupted_exit_status, stop_on_signals

__all__ = [
    "apply_changed_learning_rates",
    "check_finite_training",
    "check_resume_checkpoint",
    "claimed_run_dir",
    "claims_run_dir",
    "exit_on_config_error",
    "hydra_groups",
    "hydra_overrides_for_rank",
    "newest_teacher_checkpoint",
    "REFERENCE_TEACHER",
    "prepare_run_dir",
    "reduce_over_ranks",
    "register_resolvers",
    "resume_config",
    "resume_is_complete",
    "resume_on_ranks",
    "run_recipe",
    "save_iteration_checkpoint",
    "save_on_main_rank",
    "stop_report",
    "time_budget_spent",
]

#: Where the teacher recipe writes its runs' last checkpoints (conf/ppo_teacher.yaml's hydra.run.dir).
TEACHER_CHECKPOINT_GLOB = "outputs/ppo_teacher/*/*/checkpoints/last.pt"

#: Exit status of a recipe stopped by bad input (argparse's convention).
CONFIG_ERROR_EXIT = 2
#: Exit status of a run stopped by Ctrl-C (the shell's 128 + SIGINT).
INTERRUPTED_EXIT = 130
#: Exit status of a rank whose collective failed (another rank died or stalled).
DISTRIBUTED_ERROR_EXIT = 1


def register_resolvers() -> None:
    """Registers ``${resume_run_dir:<resume>,<default>}`` and ``${resume_output_subdir:<resume>,<time>}`` with OmegaConf.

    ``resume_run_dir`` is the run folder of the checkpoint being resumed (the folder
    above its ``checkpoints/``) or, for a new run, ``<default>`` made unique
    (:func:`~parkour_torchrl.utils.run_folder.unique_run_dir`: ``<default>_2`` when a
    launch in the same second took it), so a resumed run keeps writing its CSV, W&B
    files, plot and checkpoints where it started and a new one never lands in another's.
    ``resume_output_subdir`` puts Hydra's record of a resumed launch (config,
    overrides) in ``.hydra/resume_<time>`` instead of over the original ``.hydra``; in a
    Hydra job it first claims the run folder
    (:func:`~parkour_torchrl.utils.run_folder.claim_run_dir`), before Hydra writes its
    record there: a folder that holds another run, or that a running job holds, is
    refused in one line (exit status 2). Calling it again is harmless.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> register_resolvers()
        >>> cfg = OmegaConf.create({"resume": "runs/a/checkpoints/last.pt", "dir": "${resume_run_dir:${resume},runs/new}"})
        >>> cfg.dir
        'runs/a'
    """
    from omegaconf import OmegaConf

    def run_dir(resume: Any, default: str) -> str:
        found = run_dir_of_checkpoint(resume)
        if found is not None and found.is_dir() and not os.access(found, os.W_OK):
            # before Hydra opens its log there (its error would be a traceback)
            _refuse(f"run folder {found} of resume={resume} cannot be written (no write permission); "
                    "branch into a writable folder with hydra.run.dir=<dir>")
        return str(found) if found is not None else unique_run_dir(default)

    def output_subdir(resume: Any, time: str) -> str:
        _claim_hydra_run_dir(resume)
        return f".hydra/resume_{time}" if resume else ".hydra"

    for name, fn in (("resume_run_dir", run_dir), ("resume_output_subdir", output_subdir)):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


def _claim_hydra_run_dir(resume: Any) -> None:
    # Hydra resolves hydra.output_subdir after it made the run folder and before it writes
    # its record there: the last moment to refuse a folder without touching what it holds.
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    if not HydraConfig.initialized():
        return
    hydra_cfg = HydraConfig.get()
    output_dir = OmegaConf.select(hydra_cfg, "runtime.output_dir", default=None, throw_on_missing=False)
    if not output_dir:  # resolved before Hydra set the job's folder (e.g. --cfg hydra): nothing to claim yet
        return
    try:
        claim_run_dir(output_dir, resume or None)
    except ConfigError as error:
        _refuse(str(error))


def _refuse(message: str) -> None:
    # A resolver's refusal: one line and exit status 2 (an exception would reach Hydra, which prints its own).
    from hydra.core.hydra_config import HydraConfig

    program = HydraConfig.get().job.name if HydraConfig.initialized() else Path(sys.argv[0]).stem
    report_error(program, message)
    raise SystemExit(CONFIG_ERROR_EXIT)


def resume_config(cfg: Any, overrides: Sequence[str], groups: Sequence[str] = ()) -> Any:
    """``cfg`` itself for a new run; for ``cfg.resume``, the checkpoint's config with ``overrides`` on top.

    ``groups`` names the config groups (``HydraConfig.get().runtime.choices``), whose
    saved choice replaces the default one whole.

    See :func:`~parkour_torchrl.utils.config.config_for_resume`. A checkpoint without a
    saved configuration (written outside a recipe) leaves ``cfg`` as it is.

    Not TorchRL's ``torchrl.checkpoint.resume_config``: it reads only TorchRL's own
    checkpoint folders (a recipe's ``last.pt`` is "an invalid manifest" to it), and it
    applies a group choice such as ``model=mlp_small`` as a plain key, replacing the
    saved ``model`` section by the string ``"mlp_small"``, where this composes the
    option's config (both checked in ``tests/utils/test_torchrl_run_utilities.py``).

    Raises:
        CheckpointError: the checkpoint is missing or unreadable (naming it).
    """
    if not cfg.get("resume"):
        return cfg
    saved = load_checkpoint(cfg.resume).get("config")
    return cfg if saved is None else config_for_resume(cfg, saved, overrides, groups)


def prepare_run_dir(checkpoint: dict[str, Any], resume: str | os.PathLike, run_dir: str | os.PathLike, exp_name: str) -> str:
    """Readies ``run_dir`` for a run resumed from ``checkpoint``; returns a line saying what was done.

    * Resumed in the checkpoint's own run folder (the default): refused if that
      folder's ``checkpoints/last.pt`` is newer than the checkpoint, since continuing
      would overwrite it and duplicate the CSV rows after the checkpoint (resume from
      ``last.pt``, or branch into a new folder with ``hydra.run.dir=<dir>``);
      otherwise CSV rows past the checkpoint (a logged iteration whose checkpoint was
      never written) are dropped.
    * Resumed into another folder (a branch): the original run's CSV rows up to the
      checkpoint are copied there, so its CSV and plot cover the whole run.

    Raises:
        ConfigError: for the refusal above, naming both checkpoints.
    """
    run_dir, resume = Path(run_dir).resolve(), Path(resume).resolve()
    iteration = int(checkpoint["iteration"])
    origin = run_dir_of_checkpoint(resume)
    if origin is not None and origin.resolve() == run_dir:
        last = run_dir / "checkpoints" / "last.pt"
        if last.is_file() and last.resolve() != resume:
            last_iteration = int(load_checkpoint(last)["iteration"])
            if last_iteration > iteration:
                raise ConfigError(
                    f"{last} is at iteration {last_iteration}, newer than {resume.name} (iteration {iteration}): "
                    f"continuing in {run_dir} would overwrite it; resume from {last}, or branch into a new "
                    f"folder with hydra.run.dir=<dir>"
                )
        scalars = csv_scalars_dir(run_dir, exp_name)
        dropped = keep_scalars_through(scalars, iteration) if scalars.is_dir() else 0
        extra = f", {dropped} CSV rows past it dropped" if dropped else ""
        return f"resuming in {run_dir} after iteration {iteration}{extra}"
    if origin is not None and csv_scalars_dir(origin, exp_name).is_dir():
        keep_scalars_through(csv_scalars_dir(origin, exp_name), iteration, csv_scalars_dir(run_dir, exp_name))
        return f"resuming {origin} after iteration {iteration} as a new run in {run_dir} (its CSV up to there copied)"
    return f"resuming after iteration {iteration} as a new run in {run_dir}"


#: The reference CPU teacher committed with the repository (weights only, docs/cpu_training.md):
#: what ``recipes/student.py`` distils when no teacher is given and none was trained.
REFERENCE_TEACHER = Path("pretrained") / "teacher_moe_cpu.pt"


def newest_teacher_checkpoint(root: str | os.PathLike = ".",
                              reference: str | os.PathLike | None = REFERENCE_TEACHER) -> Path:
    """The most recently written ``outputs/ppo_teacher/*/*/checkpoints/last.pt`` under ``root``, else ``root/reference``.

    Args:
        root: the folder the recipes run in.
        reference: the teacher to fall back to when no run has written one
            (:data:`REFERENCE_TEACHER`); ``None`` falls back to nothing.

    Raises:
        ConfigError: when there is neither, saying how to train one.

    Examples:
        >>> import tempfile
        >>> newest_teacher_checkpoint(tempfile.mkdtemp())
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: teacher is not set and there is no outputs/ppo_teacher/*/*/checkpoints/last.pt to default to; train one with `python recipes/ppo_teacher.py model=moe`, or pass teacher=<checkpoint>
    """
    found = [p for p in Path(root).glob(TEACHER_CHECKPOINT_GLOB) if p.is_file()]
    if not found and reference is not None and (Path(root) / reference).is_file():
        return Path(root) / reference
    if not found:
        raise ConfigError(
            f"teacher is not set and there is no {TEACHER_CHECKPOINT_GLOB} to default to; train one with "
            "`python recipes/ppo_teacher.py model=moe`, or pass teacher=<checkpoint>"
        )
    return max(found, key=lambda p: p.stat().st_mtime)


def hydra_groups(choices: Mapping[str, Any]) -> list[str]:
    """The recipe's own config groups among Hydra's ``runtime.choices`` (``hydra/...`` left out)."""
    return [name for name in choices if not name.startswith("hydra")]


@contextlib.contextmanager
def exit_on_config_error(program: str) -> Iterator[None]:
    """Turns a :class:`ConfigError` raised in the block into ``<program>: error: <message>`` and exit status 2.

    Examples:
        >>> with exit_on_config_error("demo"):
        ...     raise ConfigError("algo.gamma must be a number in (0, 1], got 2.0")
        Traceback (most recent call last):
        ...
        SystemExit: 2
    """
    try:
        yield
    except ConfigError as error:
        report_error(program, str(error))  # under a multirun, also the failed job's line (hydra_app.sweep_job)
        raise SystemExit(CONFIG_ERROR_EXIT) from None


def resume_is_complete(checkpoint: Mapping[str, Any], resume: str | os.PathLike, max_iterations: int) -> bool:
    """Whether the run ``resume`` continues already reached ``max_iterations`` (and says so, with what to raise)."""
    done = checkpoint["iteration"] + 1
    if done < max_iterations:
        return False
    print(f"nothing to do: {resume} completed {done} of algo.max_iterations={max_iterations} iterations; "
          "raise algo.max_iterations to train further")
    return True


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


def check_resume_checkpoint(checkpoint: Mapping[str, Any], resume: str | os.PathLike, cfg: Mapping[str, Any],
                            recipe: str, kept: Sequence[str]) -> None:
    """Refuses, in one line, a ``resume`` checkpoint that this recipe cannot continue as configured.

    Before anything is built: a weights-only copy (no optimizer or random state), a
    checkpoint of the other recipe (its ``model_config`` kind), and a setting of ``kept``
    (dotted; a section compares leaf by leaf) that the command line changed although the
    checkpoint's networks, noise generators or curriculum depend on it.

    Args:
        checkpoint: the loaded checkpoint.
        resume: its path (named in the message).
        cfg: the run's configuration (the checkpoint's, with the command line's overrides).
        recipe: ``"ppo_teacher"`` or ``"student"``.
        kept: the settings a resume cannot change.

    Raises:
        ConfigError: naming the setting and both values, or what the file is.

    Examples:
        >>> saved = {"config": {"student": {"hidden_size": 512}}, "model_config": {"kind": "student"}}
        >>> check_resume_checkpoint(saved, "last.pt", {"student": {"hidden_size": 256}}, "student", ["student.hidden_size"])
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: last.pt was trained with student.hidden_size=512, not student.hidden_size=256: a resumed run keeps it (drop the override, or start a new run)
    """
    if checkpoint.get("weights_only"):
        raise CheckpointError(f"resume={resume} is a weights-only copy (scripts/weights_only.py): it has no "
                              "optimizer or random state to continue from; resume from the run's "
                              "checkpoints/last.pt")
    kind = (checkpoint.get("model_config") or {}).get("kind", "teacher")
    want = "student" if recipe == "student" else "teacher"
    if kind != want:
        raise CheckpointError(f"resume={resume} is a {kind} checkpoint; recipes/{recipe}.py continues "
                              f"{want} runs (resume it with recipes/{'student' if kind == 'student' else 'ppo_teacher'}.py)")
    saved = checkpoint.get("config") or {}
    for key in kept:
        for leaf, new, old in _differences(lookup(cfg, key), lookup(saved, key), key):
            raise ConfigError(f"{resume} was trained with {leaf}={_show(old)}, not {leaf}={_show(new)}: "
                              "a resumed run keeps it (drop the override, or start a new run)")


def _show(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _differences(new: Any, old: Any, key: str) -> Iterator[tuple[str, Any, Any]]:
    from omegaconf import OmegaConf

    if OmegaConf.is_config(new):
        new = OmegaConf.to_container(new, resolve=True)
    if new is MISSING or old is MISSING:  # a setting the checkpoint predates (or the config lost): no claim
        return
    if isinstance(new, Mapping) and isinstance(old, Mapping):
        for sub in sorted(set(new) | set(old), key=str):
            yield from _differences(new.get(sub, MISSING), old.get(sub, MISSING), f"{key}.{sub}")
    elif new != old:
        yield key, new, old


def apply_changed_learning_rates(optimizers: Mapping[str, Any], checkpoint: Mapping[str, Any],
                                 cfg: Mapping[str, Any], settings: Mapping[str, str]) -> list[str]:
    """After a resume's optimizers were restored: the learning rate a command line changed, set in its optimizer.

    A restored optimizer keeps the checkpoint's learning rate (the one the adaptive KL
    rule reached, for the teacher's), which is right unless the user asked for another:
    a setting of ``settings`` (optimizer name -> dotted setting) whose value differs from
    the checkpoint's saved one replaces every parameter group's rate.

    Returns:
        One line per changed rate (the recipes print them).

    Examples:
        >>> import torch
        >>> opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
        >>> apply_changed_learning_rates({"dagger": opt}, {"config": {"algo": {"lr": 1e-3}}},
        ...                              {"algo": {"lr": 1e-4}}, {"dagger": "algo.lr"})
        ['algo.lr=0.0001 (the checkpoint was trained with 0.001): optimizer dagger steps with it from now on']
        >>> opt.param_groups[0]["lr"]
        0.0001
    """
    saved = checkpoint.get("config") or {}
    lines = []
    for name, key in settings.items():
        new, old = lookup(cfg, key), lookup(saved, key)
        if new is MISSING or old is MISSING or new is None or float(new) == float(old):
            continue
        for group in optimizers[name].param_groups:
            group["lr"] = float(new)
        lines.append(f"{key}={new} (the checkpoint was trained with {old}): optimizer {name} steps with it from now on")
    return lines


def resume_on_ranks(checkpoint: Mapping[str, Any], resume: str | os.PathLike, run_dir: str | os.PathLike,
                    exp_name: str, max_iterations: int, ctx: DistributedContext) -> tuple[dict[str, Any], bool]:
    """This rank's share of the ``resume`` checkpoint, and whether the run it continues is complete.

    Rank 0 alone says a complete run is complete (:func:`resume_is_complete`) and
    prepares the run folder (:func:`prepare_run_dir`, its message printed), and every
    rank takes its decision; a single process is rank 0.
    """
    checkpoint = checkpoint_for_rank(checkpoint, ctx.rank, ctx.world_size, path=resume)
    if on_main_rank(lambda: resume_is_complete(checkpoint, resume, max_iterations)):
        return checkpoint, True
    message = on_main_rank(lambda: prepare_run_dir(checkpoint, resume, run_dir, exp_name))
    if ctx.is_main:
        print(message)
    return checkpoint, False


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


def time_budget_spent(start: float, max_minutes: float | None) -> bool:
    """Whether ``max_minutes`` (None: no budget) have passed since ``start`` (``time.perf_counter()``)."""
    return max_minutes is not None and time.perf_counter() - start >= 60 * max_minutes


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


def hydra_overrides_for_rank(environ: Mapping[str, str] | None = None) -> list[str]:
    """Hydra overrides for a ``torchrun`` rank other than 0: no run folder, no logs of its own.

    Every rank runs the recipe's ``@hydra.main``, and Hydra makes the run folder before
    the recipe starts: ranks launched a second apart would each make a time-stamped
    folder. Rank 0 alone writes the run; the others are pointed at a temporary folder
    (removed at exit) with Hydra's record and log files off. Append these to
    ``sys.argv`` before the Hydra main runs; rank 0 and a single process get none.

    Examples:
        >>> hydra_overrides_for_rank({"RANK": "0", "WORLD_SIZE": "2"})
        []
        >>> hydra_overrides_for_rank({"RANK": "1", "WORLD_SIZE": "2"})[:3]
        ['hydra.output_subdir=null', 'hydra/job_logging=disabled', 'hydra/hydra_logging=disabled']
    """
    environ = os.environ if environ is None else environ
    if int(environ.get("WORLD_SIZE", "1")) <= 1 or int(environ.get("RANK", "0")) == 0:
        return []
    import atexit
    import shutil
    import tempfile

    scratch = tempfile.mkdtemp(prefix=f"parkour_torchrl_rank{environ['RANK']}_")
    atexit.register(shutil.rmtree, scratch, ignore_errors=True)
    return ["hydra.output_subdir=null", "hydra/job_logging=disabled", "hydra/hydra_logging=disabled",
            f"hydra.run.dir={scratch}"]


def run_recipe(program: str, train: Callable[[Any, str], Mapping[str, Any]], cfg: Any) -> None:
    """A recipe's Hydra ``main``: resume its config, train, and exit as the recipes do.

    A :class:`ConfigError` is one line and exit status 2, and what the launch made in its
    run folder goes (:func:`~parkour_torchrl.utils.run_folder.release_run_dir`). SIGTERM
    stops a run as Ctrl-C does (:func:`~parkour_torchrl.utils.signals.stop_on_signals`);
    a stop before the first iteration says nothing was written, and a stopped run exits
    with status 128 + the signal (130 for Ctrl-C, 143 for SIGTERM). A run that cannot go
    on (:class:`~parkour_torchrl.errors.RunStoppedError`: non-finite training, a
    checkpoint that cannot be written) is one line and exit status 1. Under ``torchrun``,
    a failed collective is one line and exit status 1, so that torchrun names this rank
    and stops the others.
    """
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    try:
        with stop_on_signals(), exit_on_config_error(program):
            try:
                cfg = resume_config(cfg, hydra_cfg.overrides.task, hydra_groups(hydra_cfg.runtime.choices))
                result = train(cfg, run_dir)
            except ConfigError:
                release_run_dir(run_dir, discard=True)  # claimed by the resolver: nothing of this launch stays
                raise
    except KeyboardInterrupt:  # before the first iteration began: nothing to save
        print("interrupted before training started; nothing written")
        raise SystemExit(interrupted_exit_status()) from None
    except (DistributedError, RunStoppedError) as error:
        report_error(program, str(error))
        raise SystemExit(DISTRIBUTED_ERROR_EXIT) from None
    if result["stopped"] == "interrupted":
        raise SystemExit(interrupted_exit_status())
