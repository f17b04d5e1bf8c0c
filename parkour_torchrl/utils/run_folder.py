"""One run per run folder, and a folder of its own for every launch.

A run folder holds one run: its checkpoints, its CSV, its Hydra record. Two runs
writing the same folder destroy each other's work (the second ``last.pt`` replaces the
first, the CSV gets every iteration twice, one run's save removes the other's temporary
file), so:

* :func:`unique_run_dir` (the ``resume_run_dir`` resolver's default) gives every launch a
  folder that did not exist: ``<time>``, else ``<time>_2``, ``<time>_3``, ... (two launches
  in the same second would otherwise share it).
* :func:`claim_run_dir` refuses a folder that holds a run unless the run resumes its own
  checkpoint there, and locks the folder (``.run.lock``, an ``flock`` held until the run
  ends or the process exits) so that a second run is refused while the first writes it.
  The recipes claim it twice: in the ``resume_output_subdir`` resolver, before Hydra writes
  its record into the folder, and at the start of ``train`` (for callers without Hydra);
  the second claim of the same process is a no-op.
* :func:`release_run_dir` unlocks it; with ``discard=True`` (a launch refused before it
  trained) it also removes what the launch created there, so that bad input leaves no
  empty run folder and no ``.hydra/resume_<time>`` record behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import ConfigError

try:  # POSIX; elsewhere the folder check still runs, without the lock
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_FILE", "claim_run_dir", "claimed_run_dir", "holds_run", "release_run_dir", "unique_run_dir"]

#: The lock file in a run folder; it stays after the run (it marks the folder as a run's).
LOCK_FILE = ".run.lock"

# What a folder of a run holds, for holds_run: checkpoints, loggers' files, Hydra's record, the lock.
_RUN_MARKERS = ("checkpoints/*.pt", LOCK_FILE, "csv", "wandb", ".hydra/config.yaml")
# What a launch writes into its folder before it trains (Hydra's record and log, the lock).
_LAUNCH_FILES = (".hydra", LOCK_FILE)


@dataclass
class _Claim:
    fd: int | None
    before: set[str] = field(default_factory=set)  # the folder's paths when it was claimed
    fresh: bool = False  # the folder was this launch's own: nothing was in it before


_CLAIMS: dict[Path, _Claim] = {}
_DEFAULTS: dict[str, str] = {}
_FRESH: set[Path] = set()  # folders unique_run_dir made: nothing was in them before this launch


def unique_run_dir(default: str) -> str:
    """``default``, or ``default_2``, ``default_3``, ... : the first that does not exist, made now.

    The folder is created here (``mkdir`` is atomic), so that two launches in the same
    second get two folders; a second call with the same ``default`` in this process
    returns the same folder.

    Examples:
        >>> import tempfile
        >>> root = tempfile.mkdtemp()
        >>> a = unique_run_dir(f"{root}/2026-12-23_21-00-00")
        >>> _DEFAULTS.clear()  # another launch, in the same second
        >>> b = unique_run_dir(f"{root}/2026-12-23_21-00-00")
        >>> Path(a).name, Path(b).name
        ('2026-12-23_21-00-00', '2026-12-23_21-00-00_2')
    """
    if default in _DEFAULTS:
        return _DEFAULTS[default]
    base, candidate, n = Path(default), Path(default), 1
    while True:
        try:
            candidate.parent.mkdir(parents=True, exist_ok=True)
            candidate.mkdir()
        except FileExistsError:
            n += 1
            candidate = base.with_name(f"{base.name}_{n}")
            continue
        except OSError:  # not writable: Hydra's own mkdir names the problem
            return default
        break
    _DEFAULTS[default] = str(candidate)
    _FRESH.add(candidate.resolve())
    return str(candidate)


def holds_run(run_dir: str | os.PathLike) -> str | None:
    """What in ``run_dir`` shows that a run wrote it (a checkpoint, a logger's files, Hydra's record), or None.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> holds_run(d) is None
        True
        >>> (d / "checkpoints").mkdir(); (d / "checkpoints" / "last.pt").write_bytes(b"")
        0
        >>> holds_run(d)
        'checkpoints/last.pt'
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return None
    for pattern in _RUN_MARKERS:
        found = sorted(run_dir.glob(pattern))
        if found:
            return str(found[0].relative_to(run_dir))
    return None


def _locked_by_another(path: Path) -> bool:
    if fcntl is None or not path.is_file():
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases the probe's own lock
    return False


def _in_use(run_dir: Path) -> ConfigError:
    return ConfigError(f"{run_dir} is in use by another run ({_lock_owner(run_dir / LOCK_FILE)}): two runs in one "
                       "folder overwrite each other's checkpoints and CSV; wait for it to end, or pick another "
                       "folder with hydra.run.dir=<dir>")


def _lock_owner(path: Path) -> str:
    try:
        return f"pid {path.read_text().strip() or '?'}"
    except OSError:
        return "another process"


def claim_run_dir(run_dir: str | os.PathLike, resume: str | os.PathLike | None = None) -> None:
    """Makes ``run_dir`` this process's run folder, or refuses it in one line.

    A new run (``resume`` None), or a resumed one branching into ``run_dir``, needs a folder
    that holds no run (:func:`holds_run`); a resumed run may continue in its own checkpoint's
    folder. Either way no other process may hold the folder's lock. Claiming a folder this
    process already holds does nothing.

    Raises:
        ConfigError: the folder holds another run, is in use by another process, or cannot be written.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp()) / "run"
        >>> claim_run_dir(d); (d / LOCK_FILE).is_file()
        True
        >>> release_run_dir(d)
        >>> claim_run_dir(d)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: .../run holds a run (.run.lock): a new run needs a folder of its own ...
    """
    from parkour_torchrl.utils.config import run_dir_of_checkpoint

    run_dir = Path(run_dir).resolve()
    if run_dir in _CLAIMS:
        return
    if _locked_by_another(run_dir / LOCK_FILE):  # before "holds a run": a run writing there is the news
        raise _in_use(run_dir)
    origin = run_dir_of_checkpoint(resume) if resume else None
    if origin is None or origin.resolve() != run_dir:
        found = holds_run(run_dir)
        if found is not None:
            raise ConfigError(
                f"{run_dir} holds a run ({found}): a new run needs a folder of its own (leave hydra.run.dir at "
                f"its default, or name a new folder); to continue that run, resume=<its checkpoints/last.pt>")
    before = {str(p.relative_to(run_dir)) for p in run_dir.rglob("*")} if run_dir.is_dir() else set()
    # Hydra makes the folder and opens its log before the resolver claims it.
    fresh = run_dir in _FRESH or all(p.endswith(".log") and (run_dir / p).stat().st_size == 0 for p in before)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as error:
        raise ConfigError(f"run folder {run_dir} cannot be written ({error.strerror or error}); "
                          "pick a writable one with hydra.run.dir=<dir>") from None
    if fcntl is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise _in_use(run_dir) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _CLAIMS[run_dir] = _Claim(fd, before, fresh)


def _launch_only(paths: set[str]) -> bool:
    # Only Hydra's record, its log files and the lock: nothing that a run's training wrote.
    return all(p.split(os.sep)[0] in _LAUNCH_FILES or (os.sep not in p and p.endswith(".log")) for p in paths)


def release_run_dir(run_dir: str | os.PathLike, *, discard: bool = False) -> None:
    """Unlocks ``run_dir`` (claimed by :func:`claim_run_dir`); ``discard`` also removes what this launch made there.

    Discarding removes only what appeared since the claim, and only when that is
    nothing but Hydra's record, its log and the lock (a launch refused before it
    trained): a folder this launch created goes whole, in a resumed run's folder the
    ``.hydra/resume_<time>`` record goes. Releasing a folder not claimed does nothing.
    """
    run_dir = Path(run_dir).resolve()
    claim = _CLAIMS.pop(run_dir, None)
    if claim is None:
        return
    if claim.fd is not None:
        os.close(claim.fd)  # releases the flock
    if not discard or not run_dir.is_dir():
        return
    if claim.fresh:
        if _launch_only({str(p.relative_to(run_dir)) for p in run_dir.rglob("*")}):
            shutil.rmtree(run_dir, ignore_errors=True)
        return
    new = {str(p.relative_to(run_dir)) for p in run_dir.rglob("*")} - claim.before
    if not _launch_only(new):
        return
    for rel in sorted(new, key=lambda p: p.count(os.sep), reverse=True):  # deepest first
        path = run_dir / rel
        with contextlib.suppress(OSError):
            path.rmdir() if path.is_dir() and not path.is_symlink() else path.unlink()


@contextlib.contextmanager
def claimed_run_dir(run_dir: str | os.PathLike, resume: Any = None) -> Iterator[None]:
    """:func:`claim_run_dir` for the block, released after it; a :class:`ConfigError` out of the block
    (bad input, found before anything was trained) also discards what the launch made (:func:`release_run_dir`).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp()) / "run"
        >>> with claimed_run_dir(d):
        ...     pass
        >>> sorted(p.name for p in d.iterdir())
        ['.run.lock']
    """
    claim_run_dir(run_dir, resume)
    try:
        yield
    except ConfigError:
        release_run_dir(run_dir, discard=True)
        raise
    except BaseException:
        release_run_dir(run_dir)
        raise
    release_run_dir(run_dir)
