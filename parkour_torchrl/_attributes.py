"""A small helper shared by the switches that flip a flag on many objects for a block."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any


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
