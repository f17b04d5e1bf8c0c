"""Configuration of the procedural parkour terrain.

Every figure of the terrain lives here. Parameters that grow with difficulty are
*ramps* ``(value at difficulty 0, value at difficulty 1)``, interpolated linearly;
random parameters are *ranges* ``(low, high)`` drawn uniformly. Where a random
draw has bounds that move with difficulty, the two bounds are two ramps
(``*_low`` and ``*_high``). Defaults follow Extreme Parkour (Cheng et al. 2024,
"EP", ``legged_gym/utils/terrain.py``, ``Terrain.make_terrain``), except for the
``box`` type, which EP does not have (see :attr:`TerrainConfig.box_height`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

TERRAIN_TYPES: tuple[str, ...] = ("box", "step", "gap", "hurdle", "pads", "flat")
"""Terrain types a grid column can hold."""

GEOMETRIES: tuple[str, ...] = ("boxes", "hfield")
"""How a simulation holds its tile: a pool of boxes, or one height field (see :class:`TerrainConfig`)."""

NUM_GOALS: int = 8
"""Goals per tile: the start, one per obstacle (6), the final goal."""
NUM_OBSTACLES: int = NUM_GOALS - 2

Ramp = tuple[float, float]
Range = tuple[float, float]


def lerp(ramp: Ramp, difficulty: float) -> float:
    """Value of ``ramp`` at ``difficulty`` (linear between its two ends).

    Examples:
        >>> lerp((0.12, 0.48), 0.5)
        0.3
    """
    return ramp[0] + (ramp[1] - ramp[0]) * difficulty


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
    ``python -m parkour_torchrl.terrain.benchmark``).

    **Geometry.** ``"boxes"``: each tile is a pool of boxes, walls vertical at cell
    boundaries; smooth only. ``"hfield"``: each tile (with its ring) is one height
    field whose vertices are the height map's cell centres, as EP's terrain is one
    height field; an obstacle's wall is then a slope one cell (5 cm) wide, where
    EP's trimesh turns slopes over ``slope_treshold`` into vertical walls.
    ``None`` (default) picks ``"hfield"`` when roughness is on, else ``"boxes"``.

    Box heights (the type of the paper's 32 cm real-world test) grow linearly
    with the row, ``box_height = (0.12, 0.48)``: with 10 rows, row ``r`` gives
    ``0.12 + 0.04 r`` m, so **row 5 gives the paper's 0.32 m box** and row 9
    0.48 m.

    Args:
        num_rows: difficulty levels (>= 1).
        num_cols: columns (>= 1).
        types: terrain type of each weight, a subset of :data:`TERRAIN_TYPES`.
        weights: share of columns per type; non-negative, positive sum.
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
        box_height: ramp, box height (m) (deterministic, so a row has a known box).
        box_length: range, box size along x (m).
        box_width: range, box size along y (m).
        box_spacing: range, flat ground between boxes (m).
        step_height: ramp, rise of each step (m); EP's steps climb 3 rises up and
            3 down.
        step_length: range, step tread (m), plus the step height (EP).
        step_half_width: range, half width of the step corridor (m).
        gap_width: ramp, gap size along x (m).
        gap_depth: range, depth of the pit under the gaps (m).
        gap_segment_length: range, walkway between gaps (m), plus the gap width.
        gap_half_width: range, half width of the walkway (m).
        hurdle_height_low: ramp, lower bound of the hurdle height (m).
        hurdle_height_high: ramp, upper bound of the hurdle height (m).
        hurdle_thickness: ramp, hurdle size along x (m).
        hurdle_spacing: range, distance between hurdles (m).
        hurdle_half_width: range, half width of the hurdles (m).
        pad_length_low: ramp, lower bound of the pad length along x (m).
        pad_length_high: ramp, upper bound of the pad length along x (m).
        pad_width: pad size along y (m).
        pad_thickness: thickness of a pad slab (m). A pad is a box rolled about
            x, so the side face under its raised edge leans out past the edge by
            ``pad_thickness * sin(roll)``; that overhang must stay under half a
            cell, where the height map (the upper surface at cell centres) puts
            the drop to the pit, as EP's height-field pads have it (vertical walls
            at the pad's last cell, ``legged_gym/utils/terrain.py``,
            ``parkour_terrain``). 0.05 m at the steepest default tilt: 2.2 cm.
        pad_gap_low: ramp, lower bound of the x gap between pads (m; may be
            negative: pads then overlap in x, as in EP).
        pad_gap_high: ramp, upper bound of the x gap between pads (m).
        pad_lateral_low: ramp, lower bound of the alternating lateral offset (m).
        pad_lateral_high: ramp, upper bound of the alternating lateral offset (m).
        pad_incline: ramp, height (m) of a pad's raised side edge above its centre
            (the opposite edge is as much below); the tilt alternates sign.
        pit_depth: range, depth of the pit under the pads (m).
        flat_spacing: range, distance between goals on flat tiles (m).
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

    Examples:
        >>> cfg = TerrainConfig(num_rows=4, num_cols=6)
        >>> cfg.column_types()
        ('box', 'step', 'gap', 'hurdle', 'pads', 'flat')
        >>> round(cfg.box_height_at(5 / 9), 3)
        0.32
    """

    num_rows: int = 10
    num_cols: int = 10
    types: tuple[str, ...] = TERRAIN_TYPES
    weights: tuple[float, ...] = (0.1, 0.1, 0.2, 0.2, 0.2, 0.2)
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
    # box
    box_height: Ramp = (0.12, 0.48)
    box_length: Range = (0.8, 1.2)
    box_width: Range = (1.0, 1.6)
    box_spacing: Range = (0.8, 1.2)
    # step (EP parkour_step)
    step_height: Ramp = (0.1, 0.45)
    step_length: Range = (0.3, 1.5)
    step_half_width: Range = (0.5, 1.0)
    # gap (EP parkour_gap)
    gap_width: Ramp = (0.1, 0.8)
    gap_depth: Range = (0.2, 1.0)
    gap_segment_length: Range = (0.8, 1.5)
    gap_half_width: Range = (0.6, 1.2)
    # hurdle (EP parkour_hurdle)
    hurdle_height_low: Ramp = (0.1, 0.2)
    hurdle_height_high: Ramp = (0.15, 0.4)
    hurdle_thickness: Ramp = (0.1, 0.4)
    hurdle_spacing: Range = (1.2, 2.2)
    hurdle_half_width: Range = (0.4, 0.8)
    # pads (EP parkour)
    pad_length_low: Ramp = (0.9, 0.6)
    pad_length_high: Ramp = (1.0, 0.8)
    pad_width: float = 1.0
    pad_thickness: float = 0.05
    pad_gap_low: Ramp = (-0.1, -0.1)
    pad_gap_high: Ramp = (0.1, 0.4)
    pad_lateral_low: Ramp = (0.2, 0.2)
    pad_lateral_high: Ramp = (0.3, 0.4)
    pad_incline: Ramp = (0.0, 0.25)
    pit_depth: Range = (0.2, 1.0)
    # flat
    flat_spacing: Range = (1.5, 2.4)
    # edge mask (EP: slope threshold 1.5 x 0.05 m cells, one-cell dilation)
    edge_threshold: float = 0.075
    edge_dilation: int = 1
    safety_floor_z: float = -3.0
    ring_width: float = 2.0

    _positive_fields = (
        "tile_length", "tile_width", "horizontal_scale", "roughness_scale", "roughness_step", "platform_length",
        "spawn_x", "ground_thickness", "pad_width", "pad_thickness", "edge_threshold",
    )
    _non_negative_fields = ("final_margin", "lateral_offset", "ring_width")
    _ramp_fields = (
        "box_height", "step_height", "gap_width", "hurdle_height_low", "hurdle_height_high",
        "hurdle_thickness", "pad_length_low", "pad_length_high", "pad_lateral_low",
        "pad_lateral_high", "pad_incline",
    )
    _signed_ramp_fields = ("pad_gap_low", "pad_gap_high")
    _range_fields = (
        "roughness", "box_length", "box_width", "box_spacing", "step_length", "step_half_width", "gap_depth",
        "gap_segment_length", "gap_half_width", "hurdle_spacing", "hurdle_half_width",
        "pit_depth", "flat_spacing",
    )

    def __post_init__(self) -> None:
        if isinstance(self.roughness, (int, float)) and not isinstance(self.roughness, bool):
            self.roughness = (float(self.roughness), float(self.roughness))  # one number: u[h, h]
        self.types = tuple(self.types)
        self.weights = tuple(float(w) for w in self.weights)
        for name in ("num_rows", "num_cols"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"TerrainConfig.{name} must be an integer >= 1, got {value!r}")
        unknown = [t for t in self.types if t not in TERRAIN_TYPES]
        if unknown or not self.types:
            raise ValueError(
                f"TerrainConfig.types has unknown or no types {unknown or list(self.types)!r};"
                f" allowed: {TERRAIN_TYPES}"
            )
        if len(set(self.types)) != len(self.types):
            raise ValueError(f"TerrainConfig.types must not repeat a type, got {self.types}")
        if len(self.weights) != len(self.types):
            raise ValueError(
                f"TerrainConfig.weights needs one weight per type ({len(self.types)}),"
                f" got {len(self.weights)}"
            )
        if any(not math.isfinite(w) or w < 0 for w in self.weights) or sum(self.weights) <= 0:
            raise ValueError(
                f"TerrainConfig.weights must be finite, non-negative and sum to a positive"
                f" number, got {self.weights}"
            )
        for name in self._positive_fields:
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"TerrainConfig.{name} must be positive, got {value!r}")
        for name in self._non_negative_fields:
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"TerrainConfig.{name} must be >= 0, got {value!r}")
        for name in self._ramp_fields + self._signed_ramp_fields + self._range_fields:
            value = tuple(float(v) for v in getattr(self, name))
            setattr(self, name, value)
            if len(value) != 2 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"TerrainConfig.{name} must be two finite numbers, got {value!r}")
            if name not in self._signed_ramp_fields and min(value) < 0:
                raise ValueError(f"TerrainConfig.{name} must not be negative, got {value!r}")
            if name in self._range_fields and value[0] > value[1]:
                raise ValueError(f"TerrainConfig.{name} must be (low, high) with low <= high, got {value!r}")
        if self.geometry not in GEOMETRIES + (None,):
            raise ValueError(f"TerrainConfig.geometry must be one of {GEOMETRIES} or None, got {self.geometry!r}")
        if self.geometry == "boxes" and self.rough:
            raise ValueError(
                f"TerrainConfig.roughness {self.roughness} needs geometry 'hfield' (or None), got 'boxes':"
                " box terrain is smooth (the former box patches of random height cost 20x the physics"
                " per substep and made 0.5 m terraces, not EP's 7.5 cm noise)"
            )
        if self.roughness_scale < self.horizontal_scale - 1e-12:
            raise ValueError(
                f"TerrainConfig.roughness_scale ({self.roughness_scale}) must be >= horizontal_scale"
                f" ({self.horizontal_scale}): the height map cannot hold finer noise"
            )
        if not isinstance(self.edge_dilation, int) or self.edge_dilation < 0:
            raise ValueError(f"TerrainConfig.edge_dilation must be an integer >= 0, got {self.edge_dilation!r}")
        for name in ("tile_length", "tile_width", "platform_length"):
            cells = getattr(self, name) / self.horizontal_scale
            if abs(cells - round(cells)) > 1e-6:
                raise ValueError(
                    f"TerrainConfig.{name} ({getattr(self, name)}) must be a multiple of"
                    f" horizontal_scale ({self.horizontal_scale})"
                )
        if self.spawn_x >= self.platform_length:
            raise ValueError(
                f"TerrainConfig.spawn_x ({self.spawn_x}) must lie on the start platform"
                f" (< platform_length {self.platform_length})"
            )
        if self.safety_floor_z >= -max(self.gap_depth[1], self.pit_depth[1], self.ground_thickness):
            raise ValueError(
                f"TerrainConfig.safety_floor_z ({self.safety_floor_z}) must lie below the deepest"
                " pit and the ground slabs"
            )
        steepest = math.atan2(max(self.pad_incline), self.pad_width / 2)
        overhang = self.pad_thickness * math.sin(steepest)
        if overhang >= self.horizontal_scale / 2:
            raise ValueError(
                f"TerrainConfig.pad_thickness ({self.pad_thickness}): at the steepest pad tilt"
                f" ({math.degrees(steepest):.1f} deg) the slab's side leans {overhang:.4f} m out past"
                f" the pad's edge, over the pit; it must stay under half a cell"
                f" (horizontal_scale / 2 = {self.horizontal_scale / 2}), e.g. pad_thickness <"
                f" {self.horizontal_scale / 2 / max(math.sin(steepest), 1e-12):.4f}"
            )
        self._check_fits()

    def _check_fits(self) -> None:
        """Raise if the worst-case obstacle course of a type overruns the tile."""
        usable = self.tile_length - self.final_margin
        n = NUM_OBSTACLES
        worst = {
            "box": ("box_length", self.platform_length
                    + n * (self.box_length[1] + self.box_spacing[1])),
            "step": ("step_length", self.platform_length
                     + n * (self.step_length[1] + max(self.step_height))),
            "gap": ("gap_segment_length", self.platform_length
                    + n * (self.gap_segment_length[1] + max(self.gap_width))
                    + max(self.gap_width) / 2),
            "hurdle": ("hurdle_spacing", self.platform_length + n * self.hurdle_spacing[1]
                       + max(self.hurdle_thickness)),
            "pads": ("pad_length_high", self.platform_length
                     + n * (max(self.pad_length_high) + max(self.pad_gap_high))
                     + max(self.pad_length_high)),
            "flat": ("flat_spacing", self.platform_length + n * self.flat_spacing[1]),
        }
        for terrain_type in self.types:
            name, extent = worst[terrain_type]
            if extent > usable:
                raise ValueError(
                    f"TerrainConfig.{name}: the worst-case {terrain_type!r} course is {extent:.2f} m"
                    f" long, more than tile_length - final_margin = {usable:.2f} m"
                )
        half_widths = {
            "box": self.box_width[1] / 2, "step": self.step_half_width[1],
            "gap": self.gap_half_width[1], "hurdle": self.hurdle_half_width[1],
            "pads": max(self.pad_lateral_high) + self.pad_width / 2, "flat": 0.0,
        }
        for terrain_type in self.types:
            reach = half_widths[terrain_type] + (0.0 if terrain_type == "pads" else self.lateral_offset)
            if reach > self.tile_width / 2:
                raise ValueError(
                    f"TerrainConfig.tile_width ({self.tile_width}) is too narrow for the"
                    f" {terrain_type!r} corridor (needs {2 * reach:.2f} m)"
                )

    @classmethod
    def paper(cls, **overrides) -> "TerrainConfig":
        """EP's grid: 10 difficulty rows by 40 columns (``legged_robot_config.py``, ``terrain``).

        Examples:
            >>> TerrainConfig.paper().num_cols
            40
        """
        return cls(**{"num_rows": 10, "num_cols": 40, **overrides})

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

    def box_height_at(self, difficulty: float) -> float:
        """Height (m) of the boxes of a ``box`` tile at ``difficulty``."""
        return lerp(self.box_height, difficulty)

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


__all__ = ["TERRAIN_TYPES", "GEOMETRIES", "NUM_GOALS", "NUM_OBSTACLES", "TerrainConfig", "lerp"]
