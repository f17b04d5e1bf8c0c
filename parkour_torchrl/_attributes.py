"""The one switch that flips a flag on many objects for a block, and eval mode as one such flag."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any, ContextManager

from torch import nn


@contextlib.contextmanager
def set_attribute(objects: Sequence[Any], name: str, value: Any) -> Iterator[None]:
    """Sets ``name`` to ``value`` on every object for the block; restores each one's own value on exit.

    The previous values are restored even if the block raises.

    Examples:
        >>> class Flag:
        ...     on = True
        >>> a, b = Flag(), Flag(); b.on = "b's"
        >>> with set_attribute([a, b], "on", False):
        ...     (a.on, b.on)
        (False, False)
        >>> (a.on, b.on)
        (True, "b's")
    """
    previous = [getattr(obj, name) for obj in objects]
    for obj in objects:
        setattr(obj, name, value)
    try:
        yield
    finally:
        for obj, old in zip(objects, previous):
            setattr(obj, name, old)


def eval_mode(module: Any) -> ContextManager[None]:
    """``module`` and each of its submodules in eval mode for the block; each one's own mode restored on exit.

    Anything that is not an ``nn.Module`` (a plain function policy) is left as it is.

    Examples:
        >>> from torch import nn
        >>> net = nn.Sequential(nn.Linear(2, 2), nn.Dropout())
        >>> net[1].eval()  # one submodule already in eval mode
        Dropout(p=0.5, inplace=False)
        >>> with eval_mode(net):
        ...     [m.training for m in net.modules()]
        [False, False, False]
        >>> [m.training for m in net.modules()]
        [True, True, False]
    """
    return set_attribute(list(module.modules()) if isinstance(module, nn.Module) else [], "training", False)
