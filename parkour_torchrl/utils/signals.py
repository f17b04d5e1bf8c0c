"""Signals during a run: SIGTERM stops it as Ctrl-C does, and no signal lands in the middle of a save.

* :func:`stop_on_signals` (a recipe's whole run): the first SIGINT or SIGTERM raises
  ``KeyboardInterrupt``, which the recipes' loops turn into a clean stop (checkpoint kept,
  loggers closed, plot drawn, the line that says how to resume). SIGTERM is what a
  preempted job and ``torchrun`` (to the ranks that survive a failed one) receive. Later
  signals, while the run winds down (``torchrun`` follows Ctrl-C with SIGTERM), are
  noted on stderr and ignored, so that the wind-down itself finishes.
* :func:`signals_deferred` (around a save, :func:`~parkour_torchrl.utils.checkpoint.save_checkpoint`):
  SIGINT and SIGTERM arriving inside the block are delivered when it ends. An interrupt
  raised inside ``torch.save`` would leave its zip writer half-written and surface as its
  ``RuntimeError`` (``unexpected pos``), with a traceback, instead of the interrupt.

Both act in the main thread only (Python delivers signals there); elsewhere they do nothing.
A signal ignored when the block begins stays ignored, as Python leaves SIGINT at start-up
and as POSIX shells leave it for a job started with ``&``: ``python recipes/ppo_teacher.py &``
is not stopped by a Ctrl-C meant for the foreground (``kill`` sends SIGTERM, which stops it).

TorchRL 0.15's :class:`~torchrl.checkpoint.StopOnSignal` is not used: its first signal
sets a flag for the loop to poll at an iteration's end (the recipes stop at once, and
drop the iteration in progress, which ``last.pt`` never held), and its second signal
raises ``KeyboardInterrupt`` wherever the run is, so the SIGTERM ``torchrun`` sends
after a Ctrl-C cuts the wind-down (checkpoint, loggers, plot) short; shown in
``tests/utils/test_torchrl_run_utilities.py``. It has no counterpart of
:func:`signals_deferred`.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator

__all__ = ["STOP_SIGNALS", "interrupted_exit_status", "received_stop_signal", "signals_deferred", "stop_on_signals"]

#: The signals that stop a run cleanly.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)

_received: list[int] = []  # the stop signal that :func:`stop_on_signals` turned into KeyboardInterrupt


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def received_stop_signal() -> int | None:
    """The signal that stopped the run under :func:`stop_on_signals` (None: none did)."""
    return _received[0] if _received else None


def interrupted_exit_status() -> int:
    """The shell's exit status of a run stopped by a signal: 128 + its number (130 for Ctrl-C, 143 for SIGTERM)."""
    return 128 + (received_stop_signal() or signal.SIGINT)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """The first SIGINT or SIGTERM in the block raises ``KeyboardInterrupt``; the later ones are ignored.

    Examples:
        >>> import os, signal
        >>> try:
        ...     with stop_on_signals():
        ...         os.kill(os.getpid(), signal.SIGTERM)
        ...         for _ in range(10 ** 6): pass  # the handler runs between bytecodes
        ... except KeyboardInterrupt:
        ...     print("stopped by", signal.Signals(received_stop_signal()).name, interrupted_exit_status())
        stopped by SIGTERM 143
    """
    if not _in_main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        if not _received:
            _received.append(signum)
            raise KeyboardInterrupt
        print(f"{signal.Signals(signum).name} while stopping: ignored, the run is winding down "
              "(checkpoint, loggers, plot)", file=sys.stderr)

    _received.clear()
    previous = _install(handler)
    try:
        yield
    finally:
        _restore(previous)


def _install(handler) -> dict[int, object]:
    previous = {}
    for sig in STOP_SIGNALS:
        current = signal.getsignal(sig)
        if current is None or current == signal.SIG_IGN:  # installed outside Python, or ignored on purpose
            continue
        signal.signal(sig, handler)
        previous[sig] = current
    return previous


def _restore(previous: dict[int, object]) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM arriving in the block take effect when it ends, each once, in arrival order.

    Examples:
        >>> import os, signal
        >>> done = []
        >>> with stop_on_signals():  # a run, and a save inside it
        ...     try:
        ...         with signals_deferred():
        ...             os.kill(os.getpid(), signal.SIGTERM)
        ...             for _ in range(10 ** 5): pass  # the handler runs between bytecodes
        ...             done.append("the save finished")
        ...     except KeyboardInterrupt:
        ...         done.append("then the stop")
        >>> done
        ['the save finished', 'then the stop']
    """
    if not _in_main_thread():
        yield
        return
    pending: list[int] = []
    previous = _install(lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        _restore(previous)
        for signum in dict.fromkeys(pending):
            signal.raise_signal(signum)  # now to the handler the block found
