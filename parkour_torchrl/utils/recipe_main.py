"""A recipe's Hydra main: the run-folder resolvers, one-line errors and exit statuses, the ranks' overrides.

* :func:`register_resolvers`: the ``resume_run_dir`` resolver that the recipes' Hydra
  configs use to continue a resumed run in its own run folder (claimed, before Hydra
  writes there, :mod:`~parkour_torchrl.utils.run_folder`).
* :func:`exit_on_config_error`: a :class:`~parkour_torchrl.errors.ConfigError` becomes
  one line on stderr and exit status 2; other exceptions keep their traceback. In a
  Hydra multirun the recipes' ``main`` (:func:`~parkour_torchrl.utils.hydra_app.sweep_job`)
  makes that the end of the job, not of the sweep.
* :func:`run_recipe`: a recipe's Hydra main (the resumed config, SIGTERM as Ctrl-C,
  :mod:`~parkour_torchrl.utils.signals`; a failed collective is one line and exit status 1).
* :func:`hydra_overrides_for_rank`: keeps the ``torchrun`` ranks other than 0 from
  creating run folders of their own.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import ConfigError, RunStoppedError
from parkour_torchrl.utils.config import run_dir_of_checkpoint
from parkour_torchrl.utils.distributed import DistributedError
from parkour_torchrl.utils.hydra_app import report_error
from parkour_torchrl.utils.resume import resume_config
from parkour_torchrl.utils.run_folder import claim_run_dir, release_run_dir, unique_run_dir
from parkour_torchrl.utils.signals import interrupted_exit_status, stop_on_signals

__all__ = [
    "exit_on_config_error",
    "hydra_groups",
    "hydra_overrides_for_rank",
    "register_resolvers",
    "run_recipe",
]

#: Exit status of a recipe stopped by bad input (argparse's convention).
CONFIG_ERROR_EXIT = 2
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
