"""Starting a run from a checkpoint: a resume's config, run folder and checks, and the student's default teacher.

* :func:`resume_config`: the checkpoint's configuration, with the command line's
  overrides on top.
* :func:`prepare_run_dir`: refuses to overwrite newer checkpoints, trims or copies the
  CSV so that it continues without gaps or duplicated rows.
* before a run: :func:`check_resume_checkpoint` (a resume that cannot continue as
  configured, in one line naming the setting) and :func:`resume_is_complete`; after the
  restore, :func:`apply_changed_learning_rates` (a learning rate the command line changed
  reaches its optimizer).
* under ``torchrun`` (alone, it does what one process needs): :func:`resume_on_ranks`
  (each rank's share of a checkpoint, the run folder prepared once).
* :func:`newest_teacher_checkpoint`: the teacher ``recipes/student.py`` distils when none
  is given.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import CheckpointError, ConfigError
from parkour_torchrl.utils.checkpoint import checkpoint_for_rank, load_checkpoint
from parkour_torchrl.utils.config import MISSING, config_for_resume, lookup, run_dir_of_checkpoint
from parkour_torchrl.utils.distributed import DistributedContext, on_main_rank
from parkour_torchrl.utils.loggers import csv_scalars_dir, keep_scalars_through

__all__ = [
    "apply_changed_learning_rates",
    "check_resume_checkpoint",
    "newest_teacher_checkpoint",
    "prepare_run_dir",
    "REFERENCE_TEACHER",
    "resume_config",
    "resume_is_complete",
    "resume_on_ranks",
]

#: Where the teacher recipe writes its runs' last checkpoints (conf/ppo_teacher.yaml's hydra.run.dir).
TEACHER_CHECKPOINT_GLOB = "outputs/ppo_teacher/*/*/checkpoints/last.pt"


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


def resume_is_complete(checkpoint: Mapping[str, Any], resume: str | os.PathLike, max_iterations: int) -> bool:
    """Whether the run ``resume`` continues already reached ``max_iterations`` (and says so, with what to raise)."""
    done = checkpoint["iteration"] + 1
    if done < max_iterations:
        return False
    print(f"nothing to do: {resume} completed {done} of algo.max_iterations={max_iterations} iterations; "
          "raise algo.max_iterations to train further")
    return True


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
    the checkpoint's saved one replaces the rate of the optimizer's unnamed parameter
    groups; ``"<optimizer>/<group>"`` names the groups whose ``"name"`` is ``<group>``
    (the student's ``"dagger/image"``: its CNN's ``algo.image_lr``).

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
        optimizer, _, group_name = name.partition("/")
        for group in optimizers[optimizer].param_groups:
            if group.get("name", "") == group_name:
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
