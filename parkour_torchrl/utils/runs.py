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
  one line on stderr and exit status 2; other exceptions keep their traceback.
* the loop's bookkeeping: :func:`resume_is_complete`, :func:`save_iteration_checkpoint`,
  :func:`time_budget_spent` (``algo.max_minutes``), :func:`stop_report` (the line that
  says how to continue a stopped run) and :func:`run_recipe` (a recipe's Hydra main).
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
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.checkpoint import (
    checkpoint_for_rank,
    load_checkpoint,
    make_training_checkpoint,
    rank_state,
    save_checkpoint,
)
from parkour_torchrl.utils.config import config_for_resume, run_dir_of_checkpoint
from parkour_torchrl.utils.distributed import (
    DistributedContext,
    DistributedError,
    gather_objects,
    on_main_rank,
    parameter_spread,
    reduce_metrics,
)
from parkour_torchrl.utils.loggers import csv_scalars_dir, keep_scalars_through

__all__ = [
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
    above its ``checkpoints/``) or ``<default>`` for a new run, so a resumed run keeps
    writing its CSV, W&B files, plot and checkpoints where it started.
    ``resume_output_subdir`` puts Hydra's record of a resumed launch (config,
    overrides) in ``.hydra/resume_<time>`` instead of over the original ``.hydra``.
    Calling it again is harmless.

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
        return str(found) if found is not None else default

    def output_subdir(resume: Any, time: str) -> str:
        return f".hydra/resume_{time}" if resume else ".hydra"

    for name, fn in (("resume_run_dir", run_dir), ("resume_output_subdir", output_subdir)):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


def resume_config(cfg: Any, overrides: Sequence[str], groups: Sequence[str] = ()) -> Any:
    """``cfg`` itself for a new run; for ``cfg.resume``, the checkpoint's config with ``overrides`` on top.

    ``groups`` names the config groups (``HydraConfig.get().runtime.choices``), whose
    saved choice replaces the default one whole.

    See :func:`~parkour_torchrl.utils.config.config_for_resume`. A checkpoint without a
    saved configuration (written outside a recipe) leaves ``cfg`` as it is.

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
        print(f"{program}: error: {error}", file=sys.stderr)
        raise SystemExit(CONFIG_ERROR_EXIT) from None


def resume_is_complete(checkpoint: Mapping[str, Any], resume: str | os.PathLike, max_iterations: int) -> bool:
    """Whether the run ``resume`` continues already reached ``max_iterations`` (and says so, with what to raise)."""
    done = checkpoint["iteration"] + 1
    if done < max_iterations:
        return False
    print(f"nothing to do: {resume} completed {done} of algo.max_iterations={max_iterations} iterations; "
          "raise algo.max_iterations to train further")
    return True


def save_iteration_checkpoint(payload: Mapping[str, Any], checkpoint_dir: Path, iteration: int, every: int) -> None:
    """``last.pt`` after every iteration, and ``iter_<n>.pt`` every ``every`` iterations (both atomic)."""
    save_checkpoint(payload, checkpoint_dir / "last.pt")
    if (iteration + 1) % every == 0:
        save_checkpoint(payload, checkpoint_dir / f"iter_{iteration + 1:06d}.pt")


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
        where = f"last.pt holds iteration {completed - 1}; {resume}" if completed > 0 else \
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

    A :class:`ConfigError` is one line and exit status 2; Ctrl-C before the first iteration
    says nothing was written, and an interrupted run exits with status 130. Under
    ``torchrun``, a failed collective is one line and exit status 1, so that torchrun
    names this rank and stops the others.
    """
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    try:
        with exit_on_config_error(program):
            cfg = resume_config(cfg, hydra_cfg.overrides.task, hydra_groups(hydra_cfg.runtime.choices))
            result = train(cfg, hydra_cfg.runtime.output_dir)
    except KeyboardInterrupt:  # before the first iteration began: nothing to save
        print("interrupted before training started; nothing written")
        raise SystemExit(INTERRUPTED_EXIT) from None
    except DistributedError as error:
        print(f"{program}: error: {error}", file=sys.stderr)
        raise SystemExit(DISTRIBUTED_ERROR_EXIT) from None
    if result["stopped"] == "interrupted":
        raise SystemExit(INTERRUPTED_EXIT)
