"""Configuration checks that run before anything expensive is built."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any


def _lookup(cfg: Mapping[str, Any], dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def check_positive(cfg: Mapping[str, Any], fields: Iterable[str], *, integer: bool = True) -> None:
    """Raises ``ValueError`` naming the first dotted field of ``cfg`` that is present but not positive.

    Absent fields are skipped (they belong to a config group that does not use them,
    e.g. ``model.top_k`` for an MLP).

    Args:
        cfg: a (nested) mapping, e.g. a Hydra ``DictConfig``.
        fields: dotted paths, e.g. ``"env.num_envs"``.
        integer: also require integers.

    Examples:
        >>> check_positive({"env": {"num_envs": 4}}, ["env.num_envs", "model.top_k"])
        >>> check_positive({"env": {"num_envs": 0}}, ["env.num_envs"])
        Traceback (most recent call last):
        ...
        ValueError: env.num_envs must be a positive integer, got 0
    """
    for field in fields:
        value = _lookup(cfg, field)
        if value is None:
            continue
        ok = not isinstance(value, bool) and isinstance(value, (int, float))
        if ok and integer:
            ok = float(value).is_integer()
        if not ok or value <= 0:
            kind = "a positive integer" if integer else "a positive number"
            raise ValueError(f"{field} must be {kind}, got {value!r}")
