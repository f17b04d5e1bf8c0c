"""torch's intra-op thread count, set for one phase of an iteration and restored after it."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["intra_op_threads"]


@contextlib.contextmanager
def intra_op_threads(threads: int | None) -> Iterator[None]:
    """Runs the block with ``torch.set_num_threads(threads)``, then puts the former count back.

    Why: a CPU PPO iteration has two phases that want different counts. While the env
    collects, MuJoCo's own threads step the physics and a second torch thread for the
    small policy inference only contends with them; during the update the simulation is
    idle and the update's matmuls are the whole iteration. ``None`` leaves the count as
    it is.

    Examples:
        >>> import torch
        >>> before = torch.get_num_threads()
        >>> with intra_op_threads(1):
        ...     torch.get_num_threads()
        1
        >>> torch.get_num_threads() == before
        True
    """
    if threads is None:
        yield
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a positive int or None, got {threads!r}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
