"""Configuration of the procedural parkour terrain: the grid, and the configs of its terrain types.

:class:`TerrainConfig` holds what every tile shares (grid size, tile and cell size, start
platform, roughness, geometry, edge mask, safety floor, ring) and ``type_configs``, the
config of each terrain type the grid uses. A terrain type is a
:class:`~parkour_torchrl.terrain.terrain_type.TerrainType` registered by name
(:func:`~parkour_torchrl.terrain.terrain_type.register_terrain_type`); the built-in ones
(:mod:`parkour_torchrl.terrain.builtin_types`) follow Extreme Parkour (Cheng et al. 2024,
"EP", ``legged_gym/utils/terrain.py``, ``Terrain.make_terrain``), and a type of the
user's own is defined the same way in the user's own file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain.geometry import Range, TileGeometry
from parkour_torchrl.terrain.terrain_type import Footprint, TerrainType, terrain_type_class

TERRAIN_TYPES: tuple[str, ...] = ("box", "step", "gap", "hurdle", "pads", "flat")
"""The built-in terrain types (:mod:`parkour_torchrl.terrain.builtin_types`, registered when
the package is imported), the default grid's columns. Every type a grid can hold, the
user's own included, is in the registry
(:func:`~parkour_torchrl.terrain.terrain_type.registered_terrain_types`)."""
#: EP's shares of the columns for :data:`TERRAIN_TYPES` (box, step, gap, hurdle, pads, flat).
DEFAULT_WEIGHTS: tuple[float, ...] = (0.1, 0.1, 0.2, 0.2, 0.2, 0.2)

GEOMETRIES: tuple[str, ...] = ("boxes", "hfield")
"""How a simulation holds its tile: a pool of boxes, or one height field (see :class:`TerrainConfig`)."""


@dataclass
class TerrainConfig:
    """A grid of parkour tiles: rows are difficulty levels, columns terrain types.

    Row ``r`` has difficulty ``r / (num_rows - 1)``. Column ``j`` holds the type
    whose cumulative normalised weight first exceeds ``j / num_cols`` (EP's rule),
    so the number of columns of each type follows ``weights``. Tile ``(r, c)``
    covers world ``x`` in ``[r * tile_length, (r + 1) * tile_length]`` and ``y`` in
    ``[c * tile_width, (c + 1) * tile_width]``; robots walk along ``+x``.

    The default (10 x 10 tiles) suits a small CPU run; :meth:`paper` gives EP's
    10 x 40 grid.

    **Terrain types.** ``types`` names registered
    :class:`~parkour_torchrl.terrain.terrain_type.TerrainType` s (built in: ``box``,
    ``step``, ``gap``, ``hurdle``, ``pads``, ``flat``, see
    :mod:`~parkour_torchrl.terrain.builtin_types`; or the user's own), and
    ``type_configs`` maps a type's name to its config: an instance
    (``{"box": BoxTerrain(height=(0.1, 0.3))}``) or a dict of its parameters
    (``{"box": {"height": [0.1, 0.3]}}``, as a yaml file gives it). A type it leaves
    out gets its defaults. A dict may name the registered type with a ``"type"`` key,
    so that one type appears under two names with two configs
    (``{"tall_box": {"type": "box", "height": [0.4, 0.6]}}``, ``types=("box",
    "tall_box")``). After construction ``type_configs`` holds the config of every type
    in ``types``. A type sees of the grid only its :attr:`tile_geometry` (a
    :class:`~parkour_torchrl.terrain.geometry.TileGeometry`).

    **Roughness** is EP's (``legged_gym/utils/terrain.py``, ``Terrain.add_roughness``,
    which calls Isaac Gym's ``terrain_utils.random_uniform_terrain`` on every parkour
    tile): each tile draws a height ``h ~ u[roughness]`` (EP: u[0.02, 0.06] m) and adds
    to its whole ground, obstacle tops and pit floors included, a noise field whose
    values are uniform over the multiples of ``roughness_step`` in ``[-h, h]`` on a
    grid of ``roughness_scale`` (EP's ``downsampled_scale``, 7.5 cm), interpolated
    linearly to the height-map cells and rounded to ``roughness_step`` again. It is
    off by default (``roughness=0``). Rough ground needs the height-field geometry:
    each simulation then holds its tile and its ring as one MuJoCo height field
    instead of a pool of boxes (``geometry``), at ~1.5x the smooth boxes' CPU time per
    simulation substep (23-27 against 16.5-17.3 us, 2026-12-15,
    ``python -m parkour_torchrl.benchmarks.terrain``).

    **Geometry.** ``"boxes"``: each tile is a pool of boxes, walls vertical at cell
    boundaries; smooth only. ``"hfield"``: each tile (with its ring) is one height
    field whose vertices are the height map's cell centres, as EP's terrain is one
    height field; an obstacle's wall is then a slope one cell (5 cm) wide, where
    EP's trimesh turns slopes over ``slope_treshold`` into vertical walls.
    ``None`` (default) picks ``"hfield"`` when roughness is on, else ``"boxes"``.

    Args:
        num_rows: difficulty levels (>= 1).
        num_cols: columns (>= 1).
        types: the grid's terrain types, one per weight, registered names (default: the
            built-in :data:`TERRAIN_TYPES`).
        weights: share of columns per type; non-negative, positive sum. ``None``
            (default): EP's shares for the built-in types (:data:`DEFAULT_WEIGHTS`), equal
            shares for any other list of types.
        tile_length: tile size along x (m); a multiple of ``horizontal_scale``.
        tile_width: tile size along y (m); a multiple of ``horizontal_scale``.
        horizontal_scale: cell size of the height map (m); obstacle edges are
            snapped to it.
        roughness: range ``(low, high)`` of the per-tile roughness height (m), or
            one number for both; 0 = off (smooth). EP: ``(0.02, 0.06)``.
        roughness_scale: spacing (m) of the random samples the roughness is
            interpolated from (EP ``downsampled_scale``); at least
            ``horizontal_scale``.
        roughness_step: the roughness takes multiples of this (m) (EP: ``step`` and
            ``vertical_scale``, 5 mm).
        geometry: ``"boxes"``, ``"hfield"`` or ``None`` (``"hfield"`` when roughness
            is on, else ``"boxes"``); see above.
        platform_length: flat start platform (m).
        spawn_x: spawn point along x from the tile start (m), on the platform.
        final_margin: the final goal lies at least this far before the tile end (m).
        ground_thickness: thickness of ground slabs below ``z = 0`` (m), and of the
            solid base under a height field's lowest vertex.
        lateral_offset: obstacle corridors are offset in y by ``u[-o, o]`` (m).
        edge_threshold: an x-direction height jump above this (m) marks an edge.
        edge_dilation: the edge mask is dilated by this many cells along x.
        safety_floor_z: height of the plane that catches robots leaving the tile.
        ring_width: a simulation holds, besides its own tile, every box of the
            world that comes within this distance (m) of the tile (with height
            fields: the field covers the tile grown by it): its neighbours'
            and, past the grid, EP's flat border at 0 m. EP's robots walk on one
            height field with every tile in it; a simulation here holds one tile,
            and without the ring the height map (which shows the neighbours)
            and the simulation (which would show the safety floor) disagree
            wherever a scandot lands off the tile. Scandots reach
            ``hypot(1.2, 0.75) = 1.415`` m from the base, so the default 2 m keeps
            them true while the base is within 0.58 m of its tile; 0 turns the
            ring off.
        type_configs: keyword only; ``{type name: config}``, see above.

    Raises:
        ConfigError: a bad value (the message names it and what is allowed), an
            unknown type, or a grid that cannot hold a type's worst-case course
            (its :meth:`~parkour_torchrl.terrain.terrain_type.TerrainType.footprint`).

    Examples:
        >>> cfg = TerrainConfig(num_rows=4, num_cols=6)
        >>> cfg.column_types()
        ('box', 'step', 'gap', 'hurdle', 'pads', 'flat')
        >>> cfg.type_configs["box"].height, round(cfg.type_configs["box"].height_at(5 / 9), 3)
        ((0.12, 0.48), 0.32)
        >>> low = TerrainConfig(types=("box", "flat"), weights=(1, 1), type_configs={"box": {"height": [0.1, 0.2]}})
        >>> low.type_configs["box"].height
        (0.1, 0.2)
    """

    num_rows: int = 10
    num_cols: int = 10
    types: tuple[str, ...] = TERRAIN_TYPES
    weights: tuple[float, ...] | None = None
    tile_length: float = 18.0
    tile_width: float = 4.0
    horizontal_scale: float = 0.05
    roughness: Range = (0.0, 0.0)
    roughness_scale: float = 0.075
    roughness_step: float = 0.005
    geometry: str | None = None
    platform_length: float = 2.5
    spawn_x: float = 1.0
    final_margin: float = 0.5
    ground_thickness: float = 0.5
    lateral_offset: float = 0.4
    # edge mask (EP: slope threshold 1.5 x 0.05 m cells, one-cell dilation)
    edge_threshold: float = 0.075
    edge_dilation: int = 1
    safety_floor_z: float = -3.0
    ring_width: float = 2.0
    type_configs: dict[str, TerrainType] = dataclasses.field(default_factory=dict, kw_only=True)

    _positive_fields = (
        "tile_length", "tile_width", "horizontal_scale", "roughness_scale", "roughness_step", "platform_length",
        "spawn_x", "ground_thickness", "edge_threshold",
    )
    _non_negative_fields = ("final_margin", "lateral_offset", "ring_width")

    def __post_init__(self) -> None:
        if isinstance(self.roughness, (int, float)) and not isinstance(self.roughness, bool):
            self.roughness = (float(self.roughness), float(self.roughness))  # one number: u[h, h]
        self.types = tuple(self.types)
        if self.weights is None:
            self.weights = DEFAULT_WEIGHTS if self.types == TERRAIN_TYPES else (1.0,) * len(self.types)
        self.weights = tuple(float(w) for w in self.weights)
        for name in ("num_rows", "num_cols"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"TerrainConfig.{name} must be an integer >= 1, got {value!r}")
        if not self.types:
            raise ConfigError("TerrainConfig.types must name at least one terrain type, got ()")
        if len(set(self.types)) != len(self.types):
            raise ConfigError(f"TerrainConfig.types must not repeat a type, got {self.types}")
        self.type_configs = self._resolve_type_configs()
        if len(self.weights) != len(self.types):
            raise ConfigError(
                f"TerrainConfig.weights needs one weight per type ({len(self.types)}),"
                f" got {len(self.weights)}"
            )
        if any(not math.isfinite(w) or w < 0 for w in self.weights) or sum(self.weights) <= 0:
            raise ConfigError(
                f"TerrainConfig.weights must be finite, non-negative and sum to a positive"
                f" number, got {self.weights}"
            )
        for name in self._positive_fields:
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"TerrainConfig.{name} must be positive, got {value!r}")
        for name in self._non_negative_fields:
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"TerrainConfig.{name} must be >= 0, got {value!r}")
        roughness = tuple(float(v) for v in self.roughness)
        self.roughness = roughness
        if len(roughness) != 2 or not all(math.isfinite(v) for v in roughness):
            raise ConfigError(f"TerrainConfig.roughness must be two finite numbers, got {roughness!r}")
        if min(roughness) < 0 or roughness[0] > roughness[1]:
            raise ConfigError(f"TerrainConfig.roughness must be (low, high) with 0 <= low <= high, got {roughness!r}")
        if self.geometry not in GEOMETRIES + (None,):
            raise ConfigError(f"TerrainConfig.geometry must be one of {GEOMETRIES} or None, got {self.geometry!r}")
        if self.geometry == "boxes" and self.rough:
            raise ConfigError(
                f"TerrainConfig.roughness {self.roughness} needs geometry 'hfield' (or None), got 'boxes':"
                " box terrain is smooth (the former box patches of random height cost 20x the physics"
                " per substep and made 0.5 m terraces, not EP's 7.5 cm noise)"
            )
        if self.roughness_scale < self.horizontal_scale - 1e-12:
            raise ConfigError(
                f"TerrainConfig.roughness_scale ({self.roughness_scale}) must be >= horizontal_scale"
                f" ({self.horizontal_scale}): the height map cannot hold finer noise"
            )
        if not isinstance(self.edge_dilation, int) or self.edge_dilation < 0:
            raise ConfigError(f"TerrainConfig.edge_dilation must be an integer >= 0, got {self.edge_dilation!r}")
        for name in ("tile_length", "tile_width", "platform_length"):
            cells = getattr(self, name) / self.horizontal_scale
            if abs(cells - round(cells)) > 1e-6:
                raise ConfigError(
                    f"TerrainConfig.{name} ({getattr(self, name)}) must be a multiple of"
                    f" horizontal_scale ({self.horizontal_scale})"
                )
        if self.spawn_x >= self.platform_length:
            raise ConfigError(
                f"TerrainConfig.spawn_x ({self.spawn_x}) must lie on the start platform"
                f" (< platform_length {self.platform_length})"
            )
        deepest = max([self.ground_thickness] + [self.type_configs[t].max_depth() for t in self.types])
        if self.safety_floor_z >= -deepest:
            raise ConfigError(
                f"TerrainConfig.safety_floor_z ({self.safety_floor_z}) must lie below the deepest"
                f" pit and the ground slabs ({-deepest} m)"
            )
        for terrain_type in self.types:
            self.type_configs[terrain_type].check(self.tile_geometry)
        self._check_fits()

    def _resolve_type_configs(self) -> dict[str, TerrainType]:
        """``type_configs`` as ``{name: TerrainType}``: every type of ``types`` (defaults where not given), then the rest given."""
        given = {} if self.type_configs is None else self.type_configs
        if not isinstance(given, Mapping):
            raise ConfigError(
                "TerrainConfig.type_configs must map terrain type names to TerrainType configs or dicts of"
                f" their parameters, got {type(given).__name__}"
            )
        names = list(self.types) + [name for name in given if name not in self.types]
        return {name: _type_config(name, given.get(name)) for name in names}

    def _check_fits(self) -> None:
        """Raise if the worst-case course of a type overruns the tile (its :meth:`TerrainType.footprint`)."""
        usable = self.tile_length - self.final_margin
        for terrain_type in self.types:
            config = self.type_configs[terrain_type]
            footprint = config.footprint(self.tile_geometry)
            if not isinstance(footprint, Footprint):
                raise TypeError(f"terrain type {terrain_type!r}: footprint must return a Footprint,"
                                f" got {type(footprint).__name__}")
            if footprint.length > usable:
                where = config._label(footprint.length_param) if footprint.length_param else f"type {terrain_type!r}"
                raise ConfigError(
                    f"{where}: the worst-case {terrain_type!r} course is {footprint.length:.2f} m"
                    f" long, more than TerrainConfig.tile_length - final_margin = {usable:.2f} m"
                )
            if footprint.half_width > self.tile_width / 2:
                raise ConfigError(
                    f"TerrainConfig.tile_width ({self.tile_width}) is too narrow for the"
                    f" {terrain_type!r} corridor (needs {2 * footprint.half_width:.2f} m)"
                )

    def type_config(self, name: str) -> TerrainType:
        """The config of terrain type ``name``: this grid's, or else the registered type's defaults.

        Examples:
            >>> TerrainConfig(types=("gap",), weights=(1,)).type_config("box").height
            (0.12, 0.48)
        """
        config = self.type_configs.get(name)
        return config if config is not None else terrain_type_class(name)()

    @classmethod
    def paper(cls, **overrides) -> "TerrainConfig":
        """EP's grid: 10 difficulty rows by 40 columns (``legged_robot_config.py``, ``terrain``).

        Examples:
            >>> TerrainConfig.paper().num_cols
            40
        """
        return cls(**{"num_rows": 10, "num_cols": 40, **overrides})

    @property
    def tile_geometry(self) -> TileGeometry:
        """What a terrain type sees of this grid: one tile's :class:`~parkour_torchrl.terrain.geometry.TileGeometry`."""
        return TileGeometry(self.tile_length, self.tile_width, self.horizontal_scale, self.platform_length,
                            self.spawn_x, self.final_margin, self.ground_thickness, self.lateral_offset)

    @property
    def rough(self) -> bool:
        """Whether the tiles are roughened (``roughness`` above 0)."""
        return self.roughness[1] > 0

    @property
    def uses_hfield(self) -> bool:
        """Whether each simulation holds its tile as one height field (``geometry``).

        Examples:
            >>> TerrainConfig().uses_hfield, TerrainConfig(roughness=(0.02, 0.06)).uses_hfield
            (False, True)
        """
        return self.geometry == "hfield" or (self.geometry is None and self.rough)

    def difficulty(self, row: int) -> float:
        """Difficulty of ``row``: ``row / (num_rows - 1)`` (0 for a single row)."""
        return row / (self.num_rows - 1) if self.num_rows > 1 else 0.0

    def column_types(self) -> tuple[str, ...]:
        """Terrain type of every column, by EP's cumulative-proportion rule."""
        total = sum(self.weights)
        cumulative, acc = [], 0.0
        for w in self.weights:
            acc += w / total
            cumulative.append(acc)
        # the last type that has columns closes the interval, whatever the rounding
        last = max(i for i, w in enumerate(self.weights) if w > 0)
        cumulative[last] = 2.0
        out = []
        for j in range(self.num_cols):
            choice = j / self.num_cols + 1e-3
            out.append(next(t for t, c, w in zip(self.types, cumulative, self.weights)
                            if choice < c and w > 0))
        return tuple(out)

    def replace(self, **changes) -> "TerrainConfig":
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


def _type_config(name: str, given: Any) -> TerrainType:
    """One entry of ``TerrainConfig.type_configs`` as a :class:`TerrainType` (see there)."""
    where = f"TerrainConfig.type_configs[{name!r}]"
    if given is None:
        try:
            return terrain_type_class(name)()
        except ConfigError as error:
            raise ConfigError(f"TerrainConfig.types: {error}, or give its config in type_configs") from None
    if isinstance(given, TerrainType):
        if not dataclasses.is_dataclass(given):
            raise ConfigError(f"{where}: {type(given).__name__} must be a dataclass")
        return given
    if isinstance(given, Mapping):
        params = dict(given)
        cls = terrain_type_class(params.pop("type", name))
        try:
            return cls(**params)
        except TypeError as error:  # a misspelt or missing parameter
            raise ConfigError(f"{where}: {error}") from None
    raise ConfigError(f"{where} must be a TerrainType config or a dict of its parameters, got {type(given).__name__}")


__all__ = ["DEFAULT_WEIGHTS", "GEOMETRIES", "TERRAIN_TYPES", "TerrainConfig"]
