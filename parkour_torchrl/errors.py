"""The exceptions that mean "bad input", as opposed to a bug.

The recipes print a :class:`ConfigError` as one line and exit non-zero; any other
exception keeps its traceback. Both subclass the built-in type a caller would catch
anyway (``ValueError``, ``FileNotFoundError``), so library users need not know them.
"""

from __future__ import annotations

__all__ = ["CheckpointError", "CheckpointNotFoundError", "CheckpointWriteError", "ConfigError", "NonFiniteTrainingError",
           "RunStoppedError"]


class ConfigError(ValueError):
    """A setting, argument or input file that cannot be used; the message names it and what is allowed.

    Examples:
        >>> try:
        ...     raise ConfigError("algo.gamma must be a number in (0, 1], got 2.0")
        ... except ValueError as err:
        ...     print(err)
        algo.gamma must be a number in (0, 1], got 2.0
    """


class CheckpointError(ConfigError):
    """A checkpoint file that is unreadable (truncated, corrupt) or not the kind of checkpoint expected."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """No checkpoint file at the given path."""


class RunStoppedError(RuntimeError):
    """A run that cannot go on, through no bug: the message says why and what the last good checkpoint holds.

    The recipes print it as one line and exit with status 1 (their loggers closed and plot drawn first).
    """


class NonFiniteTrainingError(RunStoppedError):
    """A loss, gradient or weight that is NaN or infinite: training would go on with garbage."""


class CheckpointWriteError(RunStoppedError, OSError):
    """A checkpoint that cannot be written (a full disk, a folder without write permission)."""
