"""Logger construction for the recipes: a CSV log always, W&B (offline by default) or TensorBoard on request."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger, get_logger

LOGGER_KINDS: tuple[str, ...] = ("csv", "wandb", "tensorboard")
WANDB_MODES: tuple[str, ...] = ("offline", "online", "disabled")


def make_loggers(
    kind: str,
    run_dir: str | os.PathLike,
    *,
    exp_name: str = "run",
    wandb_mode: str = "offline",
    wandb_project: str | None = "parkour_torchrl",
    config: Mapping[str, Any] | None = None,
) -> list[Logger]:
    """torchrl loggers writing into ``run_dir``: a ``CSVLogger`` and a ``WandbLogger`` or ``TensorboardLogger``.

    Each is built by TorchRL's :func:`~torchrl.record.loggers.get_logger`; this adds
    the CSV log beside the others, W&B's offline default and the checked settings.

    The CSV is written in every case (``run_dir/csv/<exp_name>/scalars/<name>.csv``,
    one ``step,value`` line per call), so that curves can be plotted without W&B.
    W&B runs offline unless ``wandb_mode="online"``; in offline mode nothing
    tries to reach the network (``WANDB_MODE=offline`` is set before
    ``wandb.init``) and the run lands in ``run_dir/wandb``. TensorBoard's event files land
    in ``run_dir/tensorboard/<exp_name>`` (``tensorboard --logdir run_dir/tensorboard``);
    it needs the ``tensorboard`` package (``pip install -e .[tensorboard]``).

    Args:
        kind: ``"csv"``, ``"wandb"`` or ``"tensorboard"``.
        run_dir: the run directory.
        exp_name: the experiment name.
        wandb_mode: ``"offline"``, ``"online"`` or ``"disabled"``.
        wandb_project: the W&B project.
        config: hyperparameters to record (W&B config / CSV text).

    Returns:
        The loggers, CSV first.

    Examples:
        >>> import tempfile
        >>> loggers = make_loggers("csv", tempfile.mkdtemp(), exp_name="demo")
        >>> log_metrics(loggers, {"loss": 1.0}, step=0)
        >>> [type(lg).__name__ for lg in loggers]
        ['CSVLogger']
    """
    if kind not in LOGGER_KINDS:
        raise ValueError(f"logger kind must be one of {LOGGER_KINDS}, got {kind!r}")
    if wandb_mode not in WANDB_MODES:
        raise ValueError(f"logger.mode must be one of {WANDB_MODES}, got {wandb_mode!r}")
    run_dir = Path(run_dir)
    # TorchRL's factory builds each (its CSV logger writes logged videos as MP4, not as tensor dumps)
    loggers: list[Logger] = [get_logger("csv", str(run_dir / "csv"), exp_name)]
    if kind == "wandb":
        # Set before wandb is initialised so that offline never touches the network.
        os.environ["WANDB_MODE"] = wandb_mode
        os.environ.setdefault("WANDB_SILENT", "true")
        (run_dir / "wandb").mkdir(parents=True, exist_ok=True)
        loggers.append(get_logger("wandb", str(run_dir), exp_name, wandb_kwargs={
            "offline": wandb_mode != "online", "project": wandb_project, "log_env_packages": False, "mode": wandb_mode}))
    elif kind == "tensorboard":
        try:
            import tensorboard  # noqa: F401  (torch's SummaryWriter needs it)
        except ImportError:
            raise ImportError(
                "logger=tensorboard needs the tensorboard package: pip install -e .[tensorboard]"
            ) from None
        loggers.append(get_logger("tensorboard", str(run_dir / "tensorboard"), exp_name))
    if config is not None:
        for lg in loggers:
            # SummaryWriter.add_hparams takes flat scalars and strings only
            lg.log_hparams(_flat_hparams(config) if kind == "tensorboard" and lg is not loggers[0] else dict(config))
    return loggers


def _flat_hparams(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flat_hparams(value, f"{name}."))
        else:
            flat[name] = value if isinstance(value, (bool, int, float, str)) else str(value)
    return flat


def log_metrics(loggers: Sequence[Logger], metrics: Mapping[str, float], step: int) -> None:
    """Logs ``metrics`` (name -> scalar) at ``step`` to every logger."""
    for lg in loggers:
        lg.log_metrics(dict(metrics), step=step)


def csv_scalars_dir(run_dir: str | os.PathLike, exp_name: str = "run") -> Path:
    """Where :func:`make_loggers` writes the CSV scalars of a run."""
    return Path(run_dir) / "csv" / exp_name / "scalars"


def close_loggers(loggers: Sequence[Logger]) -> None:
    """Finishes the W&B run (flushing the offline files) and closes TensorBoard's writer; the CSV needs nothing."""
    for lg in loggers:
        experiment = getattr(lg, "experiment", None)
        for name in ("finish", "close"):  # wandb's Run.finish, torch's SummaryWriter.close
            method = getattr(experiment, name, None)
            if callable(method):
                method()
                break


def keep_scalars_through(source_dir: str | os.PathLike, last_step: int, dest_dir: str | os.PathLike | None = None) -> int:
    """Keeps the CSV rows of steps ``<= last_step``, in place or copied to ``dest_dir``; returns rows dropped.

    A resumed run continues the CSV of the run it resumes. Rows past the checkpoint's
    iteration come from an iteration that was logged but never checkpointed (the run
    was killed in between) and would be written again: in place they are removed.
    With ``dest_dir`` (a run resumed into a new folder), the rows up to the
    checkpoint are copied there, so that the new run's CSV and plot cover the whole
    run. A partial last line (a write cut off by a kill) is dropped too.

    Args:
        source_dir: a ``scalars`` directory (:func:`csv_scalars_dir`).
        last_step: the last step to keep.
        dest_dir: where to write; ``None`` rewrites ``source_dir``.

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "loss.csv").write_text("0,1.0\\n1,0.5\\n2,0.25\\n")
        >>> keep_scalars_through(d, 1), (d / "loss.csv").read_text()
        (1, '0,1.0\\n1,0.5\\n')
    """
    source_dir = Path(source_dir)
    dest_dir = source_dir if dest_dir is None else Path(dest_dir)
    dropped = 0
    for path in sorted(source_dir.rglob("*.csv")):
        kept = []
        for line in path.read_text().splitlines():
            step, sep, value = line.partition(",")
            try:
                ok = bool(sep) and float(step) <= last_step and value.strip() != ""
                float(value)
            except ValueError:
                ok = False
            if ok:
                kept.append(line + "\n")
            else:
                dropped += 1
        target = dest_dir / path.relative_to(source_dir)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("".join(kept))
    return dropped
