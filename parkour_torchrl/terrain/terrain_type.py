"""Terrain types: one self-contained config per type, registered by name.

A terrain type is a dataclass subclass of :class:`TerrainType`: its fields are its
parameters, :meth:`TerrainType.generate` builds one tile of it from a
:class:`~parkour_torchrl.terrain.tiles.TileBuilder`, and :meth:`TerrainType.footprint`
says how far its course can reach at worst, so that a grid that cannot hold it is
refused before anything is built. :func:`register_terrain_type` gives it the name a
:class:`~parkour_torchrl.terrain.TerrainConfig` (and a yaml file) lists it by. The
built-in types (:mod:`parkour_torchrl.terrain.builtin_types`) are defined the same way,
so a type of the user's own is a class in the user's own file (see
``examples/custom_terrain_type.py``). The shape follows mjlab's ``SubTerrainCfg`` (one
config class per sub-terrain, holding its parameters and its generating function).

Parameters that grow with difficulty are *ramps* ``(value at difficulty 0, value at
difficulty 1)``, interpolated by :func:`lerp`; random parameters are *ranges* ``(low,
high)`` drawn uniformly. Declaring a field with :func:`ramp_param`, :func:`range_param`
or :func:`positive_param` makes the type check it (and turn a yaml list into a tuple of
floats) when it is built; other fields are the type's own to check.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import sys
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, TypeVar

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain.geometry import Ramp, Range, TileGeometry
from parkour_torchrl.terrain.tiles import TileBuilder, TileLayout

_PARAM_KIND = "terrain_param"  # dataclass field metadata key: how a parameter is checked


def ramp_param(default: Ramp, *, signed: bool = False) -> Any:
    """A dataclass field for a parameter that grows with difficulty: ``(at 0, at 1)``.

    Checked as two finite numbers, non-negative unless ``signed``.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Example:
        ...     height: Ramp = ramp_param((0.1, 0.4))
        >>> Example().height
        (0.1, 0.4)
    """
    return dataclasses.field(default=tuple(default), metadata={_PARAM_KIND: "signed_ramp" if signed else "ramp"})


def range_param(default: Range) -> Any:
    """A dataclass field for a parameter drawn from ``u[low, high]``; checked as ``0 <= low <= high``, finite.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Example:
        ...     spacing: Range = range_param((0.8, 1.2))
        >>> Example().spacing
        (0.8, 1.2)
    """
    return dataclasses.field(default=tuple(default), metadata={_PARAM_KIND: "range"})


def positive_param(default: float) -> Any:
    """A dataclass field for a fixed positive number (m); checked as finite and > 0.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Example:
        ...     width: float = positive_param(1.0)
        >>> Example().width
        1.0
    """
    return dataclasses.field(default=default, metadata={_PARAM_KIND: "positive"})


@dataclass(frozen=True)
class Footprint:
    """The worst-case extent of a type's course on a tile, over every draw and difficulty.

    Args:
        length: how far along x (m) from the tile start its course can reach, the start
            platform included; it must stay within ``tile_length - final_margin``.
        half_width: how far (m) from the tile's centre line (``y = tile_width / 2``) its
            boxes and goals can reach, any lateral offset included; it must stay within
            ``tile_width / 2``.
        length_param: the parameter that sets ``length``, named in the error a grid that
            is too short raises.

    Examples:
        >>> Footprint(length=12.0, half_width=1.2, length_param="spacing").half_width
        1.2
    """

    length: float
    half_width: float
    length_param: str = ""


class TerrainType(abc.ABC):
    """Base class of a terrain type: subclass it as a dataclass and register it.

    A subclass is a ``@dataclass`` whose fields are the type's parameters, and defines:

    - :meth:`generate`: one tile of the type at the builder's difficulty, drawn from the
      builder's random generator (a grid gives every tile its own stream, seeded with
      ``(seed, row, col)``);
    - :meth:`footprint`: how far its course can reach at worst on a tile of a given
      :class:`~parkour_torchrl.terrain.geometry.TileGeometry`;
    - optionally :meth:`max_depth` (its deepest surface below ``z = 0``, which the grid's
      safety floor must lie under) and :meth:`check` (any other test against the tile).

    ``@register_terrain_type(name)`` (outermost, above ``@dataclass``) names it: a
    :class:`~parkour_torchrl.terrain.TerrainConfig` then lists it in ``types`` and takes
    its parameters in ``type_configs``, and a :class:`~parkour_torchrl.terrain.TerrainGrid`
    builds its tiles, height map, edges, goals and geom pools like any built-in type's.

    Attributes:
        name: the registered name (set by :func:`register_terrain_type`).

    Examples:
        >>> from dataclasses import dataclass
        >>> from parkour_torchrl.terrain import TerrainConfig, TerrainGrid, lerp
        >>> @register_terrain_type("doc_ledge")
        ... @dataclass
        ... class Ledge(TerrainType):
        ...     height: Ramp = ramp_param((0.05, 0.2))
        ...     def generate(self, tile):
        ...         top = lerp(self.height, tile.difficulty)
        ...         tile.ground(0, tile.nx, 0, tile.ny, -tile.geometry.ground_thickness)
        ...         tile.slab(tile.platform, tile.nx, 0, tile.ny, top, 0.0)  # one ledge past the platform
        ...         goals = [tile.start_goal()] + [(tile.platform + 20 * (k + 1), tile.mid) for k in range(7)]
        ...         return tile.finish(goals, {"height": top})
        ...     def footprint(self, geometry):
        ...         return Footprint(length=geometry.tile_length - geometry.final_margin, half_width=0.0)
        >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=1, types=("doc_ledge",), weights=(1,)))
        >>> round(float(grid.height_map.max()), 3), grid.col_types
        (0.2, ('doc_ledge',))
    """

    name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for spec in dataclasses.fields(self):
            kind = spec.metadata.get(_PARAM_KIND)
            if kind is not None:
                setattr(self, spec.name, self._checked(spec.name, kind, getattr(self, spec.name)))

    def _label(self, param: str) -> str:
        """``box.height``: the parameter as a message names it."""
        return f"{self.name or type(self).__name__}.{param}"

    def _checked(self, param: str, kind: str, value: Any) -> Any:
        label = self._label(param)
        if kind == "positive":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{label} must be a positive number, got {value!r}")
            return float(value)
        try:
            pair = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise ConfigError(f"{label} must be two finite numbers, got {value!r}") from None
        if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
            raise ConfigError(f"{label} must be two finite numbers, got {pair!r}")
        if kind != "signed_ramp" and min(pair) < 0:
            raise ConfigError(f"{label} must not be negative, got {pair!r}")
        if kind == "range" and pair[0] > pair[1]:
            raise ConfigError(f"{label} must be (low, high) with low <= high, got {pair!r}")
        return pair

    @abc.abstractmethod
    def generate(self, tile: TileBuilder) -> TileLayout:
        """One tile of this type at ``tile.difficulty``, drawn from ``tile.rng``.

        Add boxes with the builder (``tile.slab``, ``tile.ground``, ``tile.tilted_slab``,
        in cells along x and y, metres in z) and return ``tile.finish(goals, params)``
        with the tile's 8 goals (in cells). Draw only from ``tile.rng``: the grid seeds it
        per tile, so a grid is a function of its config and seed.
        """

    @abc.abstractmethod
    def footprint(self, geometry: TileGeometry) -> Footprint:
        """The worst-case :class:`Footprint` of this type's course on a tile of ``geometry``."""

    def max_depth(self) -> float:
        """How deep (m) below ``z = 0`` this type's surfaces can lie at worst (a pit); 0 by default."""
        return 0.0

    def check(self, geometry: TileGeometry) -> None:
        """Raise :class:`~parkour_torchrl.errors.ConfigError` if this type cannot be built on a tile of ``geometry``.

        :class:`~parkour_torchrl.terrain.TerrainConfig` already checks the
        :meth:`footprint` and :meth:`max_depth`; override for anything else.
        """


_REGISTRY: dict[str, type[TerrainType]] = {}
T = TypeVar("T", bound=type[TerrainType])


def register_terrain_type(name: str, cls: type[TerrainType] | None = None) -> Callable[[T], T] | type[TerrainType]:
    """Register a :class:`TerrainType` subclass under ``name``, as a class decorator or a call.

    Registering the same name again is refused, except by a class of the same module and
    name (the module imported again, e.g. a re-run script), which replaces the old one.

    Args:
        name: the name configs list the type by (``TerrainConfig.types``, yaml).
        cls: the class; omitted, a decorator is returned.

    Returns:
        The class (or the decorator), unchanged but for its ``name``.

    Examples:
        >>> from dataclasses import dataclass
        >>> @register_terrain_type("doc_bare")
        ... @dataclass
        ... class Bare(TerrainType):
        ...     def generate(self, tile):
        ...         tile.ground(0, tile.nx, 0, tile.ny, -tile.geometry.ground_thickness)
        ...         return tile.finish([tile.start_goal()] + [(tile.platform + 10 * k, tile.mid) for k in range(1, 8)])
        ...     def footprint(self, geometry):
        ...         return Footprint(length=geometry.platform_length + 3.5, half_width=0.0)
        >>> terrain_type_class("doc_bare") is Bare, Bare.name
        (True, 'doc_bare')
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise ConfigError(f"register_terrain_type: name must be a non-empty string without surrounding spaces, got {name!r}")

    def register(cls: T) -> T:
        if not (isinstance(cls, type) and issubclass(cls, TerrainType)):
            raise ConfigError(f"register_terrain_type({name!r}): {cls!r} is not a subclass of TerrainType")
        if not dataclasses.is_dataclass(cls):
            raise ConfigError(
                f"register_terrain_type({name!r}): {cls.__name__} must be a dataclass (put @register_terrain_type"
                " above @dataclass)"
            )
        old = _REGISTRY.get(name)
        if old is not None and old is not cls and not _same_definition(old, cls):
            raise ConfigError(
                f"register_terrain_type: {name!r} is already {old.__module__}.{old.__qualname__};"
                f" pick another name for {cls.__module__}.{cls.__qualname__}"
            )
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return register if cls is None else register(cls)


def _same_definition(a: type, b: type) -> bool:
    """Whether ``a`` and ``b`` are one class definition imported twice: the same module and
    name, or the same name in the same source file (a file loaded again under another
    module name, e.g. by a recipe's ``imports`` after the user's own import)."""
    if (a.__module__, a.__qualname__) == (b.__module__, b.__qualname__):
        return True
    return a.__qualname__ == b.__qualname__ and _source_file(a) is not None and _source_file(a) == _source_file(b)


def _source_file(cls: type) -> str | None:
    # the code of its own functions: a class keeps it even when its module left sys.modules
    for value in vars(cls).values():
        code = getattr(value, "__code__", None)
        if code is not None:
            return code.co_filename
    return getattr(sys.modules.get(cls.__module__), "__file__", None)


def terrain_type_class(name: str) -> type[TerrainType]:
    """The :class:`TerrainType` subclass registered as ``name``.

    Raises:
        ConfigError: no type has that name; the message lists the registered ones.

    Examples:
        >>> terrain_type_class("gap").__name__
        'GapTerrain'
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"terrain type {name!r} is unknown; registered: {registered_terrain_types()}"
            " (define one with @register_terrain_type)"
        ) from None


def registered_terrain_types() -> tuple[str, ...]:
    """Names of every registered terrain type, built-in ones first, in registration order.

    Examples:
        >>> registered_terrain_types()[:6]
        ('box', 'step', 'gap', 'hurdle', 'pads', 'flat')
    """
    return tuple(_REGISTRY)


__all__ = [
    "Footprint",
    "TerrainType",
    "positive_param",
    "ramp_param",
    "range_param",
    "register_terrain_type",
    "registered_terrain_types",
    "terrain_type_class",
]
