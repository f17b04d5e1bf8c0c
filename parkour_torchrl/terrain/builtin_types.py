"""The built-in terrain types: box, step, gap, hurdle, pads, flat.

Each is a :class:`~parkour_torchrl.terrain.terrain_type.TerrainType` like a user's own:
its parameters, its generator, its worst-case footprint. Defaults follow Extreme Parkour
(Cheng et al. 2024, "EP", ``legged_gym/utils/terrain.py``, ``Terrain.make_terrain`` and
the ``parkour_*`` functions it calls), except for the ``box`` type, which EP does not
have. Every type lays its course along +x from the start platform, one goal per
obstacle. The package registers them when it is imported (``parkour_torchrl.terrain``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain.geometry import NUM_OBSTACLES, Ramp, Range, TileGeometry, lerp
from parkour_torchrl.terrain.terrain_type import (
    Footprint,
    TerrainType,
    positive_param,
    ramp_param,
    range_param,
    register_terrain_type,
)
from parkour_torchrl.terrain.tiles import TileBuilder, TileLayout


@register_terrain_type("box")
@dataclass
class BoxTerrain(TerrainType):
    """Boxes to climb onto and off, on flat ground (the type of the paper's 32 cm real-world test).

    The box height is deterministic, so a row has a known box: ``height = (0.12, 0.48)``
    with 10 rows gives ``0.12 + 0.04 r`` m in row ``r``, so **row 5 gives the paper's
    0.32 m box** and row 9 0.48 m.

    Args:
        height: ramp, box height (m).
        length: range, box size along x (m).
        width: range, box size along y (m).
        spacing: range, flat ground between boxes (m).

    Examples:
        >>> round(BoxTerrain().height_at(5 / 9), 3)
        0.32
    """

    height: Ramp = ramp_param((0.12, 0.48))
    length: Range = range_param((0.8, 1.2))
    width: Range = range_param((1.0, 1.6))
    spacing: Range = range_param((0.8, 1.2))

    def height_at(self, difficulty: float) -> float:
        """Box height (m) at ``difficulty``."""
        return lerp(self.height, difficulty)

    def generate(self, tile: TileBuilder) -> TileLayout:
        thickness = tile.geometry.ground_thickness
        tile.ground(0, tile.nx, 0, tile.ny, -thickness)
        height = self.height_at(tile.difficulty)
        goals, extents = [tile.start_goal()], []
        x = tile.platform
        for _ in range(NUM_OBSTACLES):
            x0 = x + tile.uniform_cells(self.spacing)
            x1 = x0 + tile.uniform_cells(self.length)
            width = tile.uniform_cells(self.width)
            y0 = tile.mid + tile.lateral() - width // 2
            tile.slab(x0, x1, y0, y0 + width, height, -thickness)
            goals.append(((x0 + x1) / 2, y0 + width / 2))
            extents.append(tuple(v * tile.hs for v in (x0, x1, y0, y0 + width)))
            x = x1
        goals.append((x + tile.uniform_cells(self.spacing), tile.mid))
        return tile.finish(goals, {"height": height, "extents": extents})

    def footprint(self, geometry: TileGeometry) -> Footprint:
        return Footprint(length=geometry.platform_length + NUM_OBSTACLES * (self.length[1] + self.spacing[1]),
                         half_width=self.width[1] / 2 + geometry.lateral_offset, length_param="length")


@register_terrain_type("step")
@dataclass
class StepTerrain(TerrainType):
    """EP's steps (``parkour_step``): three rises up, a level tread, then down again.

    Args:
        height: ramp, rise of each step (m).
        length: range, step tread (m), plus the step height (EP).
        half_width: range, half width of the step corridor (m).
    """

    height: Ramp = ramp_param((0.1, 0.45))
    length: Range = range_param((0.3, 1.5))
    half_width: Range = range_param((0.5, 1.0))

    def generate(self, tile: TileBuilder) -> TileLayout:
        thickness = tile.geometry.ground_thickness
        tile.ground(0, tile.nx, 0, tile.ny, -thickness)
        rise = lerp(self.height, tile.difficulty)
        tread = (self.length[0] + rise, self.length[1] + rise)
        half_width = tile.uniform_cells(self.half_width)
        goals, levels = [tile.start_goal()], []
        x, level = tile.platform, 0.0
        for i in range(NUM_OBSTACLES):
            length = tile.uniform_cells(tread)
            yc = tile.mid + tile.lateral()
            # EP: three rises up, one level tread, then down again
            if i < NUM_OBSTACLES // 2:
                level += rise
            elif i > NUM_OBSTACLES // 2:
                level -= rise
            levels.append(level)
            tile.slab(x, x + length, yc - half_width, yc + half_width, level, -thickness)
            x += length
            goals.append((x - length / 2, yc))
        goals.append((x + tile.uniform_cells(tread), tile.mid))
        return tile.finish(goals, {"rise": rise, "levels": levels})

    def footprint(self, geometry: TileGeometry) -> Footprint:
        return Footprint(length=geometry.platform_length + NUM_OBSTACLES * (self.length[1] + max(self.height)),
                         half_width=self.half_width[1] + geometry.lateral_offset, length_param="length")


@register_terrain_type("gap")
@dataclass
class GapTerrain(TerrainType):
    """EP's gaps (``parkour_gap``): gaps across a walkway over a pit.

    Args:
        width: ramp, gap size along x (m).
        depth: range, depth of the pit under the gaps (m).
        segment_length: range, walkway between gaps (m), plus the gap width.
        half_width: range, half width of the walkway (m).
    """

    width: Ramp = ramp_param((0.1, 0.8))
    depth: Range = range_param((0.2, 1.0))
    segment_length: Range = range_param((0.8, 1.5))
    half_width: Range = range_param((0.6, 1.2))

    def generate(self, tile: TileBuilder) -> TileLayout:
        thickness = tile.geometry.ground_thickness
        depth = tile.uniform(self.depth)
        gap = max(1, tile.cells(lerp(self.width, tile.difficulty)))
        half_width = tile.uniform_cells(self.half_width)
        segment = (self.segment_length[0] + gap * tile.hs, self.segment_length[1] + gap * tile.hs)
        tile.slab(0, tile.nx, 0, tile.ny, -depth, -depth - thickness)  # pit floor
        tile.ground(0, tile.platform, 0, tile.ny, -depth)
        goals, gaps = [tile.start_goal()], []
        x = start = tile.platform
        for _ in range(NUM_OBSTACLES):
            x += tile.uniform_cells(segment)
            yc = tile.mid + tile.lateral()
            gap_start = x - gap // 2
            tile.ground(start, gap_start, yc - half_width, yc + half_width, -depth)
            goals.append(((start + gap_start) / 2, yc))
            gaps.append((gap_start * tile.hs, (gap_start + gap) * tile.hs))
            start = gap_start + gap
        tile.ground(start, tile.nx, 0, tile.ny, -depth)
        goals.append((start + tile.uniform_cells(self.segment_length), tile.mid))
        return tile.finish(goals, {"gap_width": gap * tile.hs, "depth": depth, "gaps": gaps})

    def footprint(self, geometry: TileGeometry) -> Footprint:
        widest = max(self.width)
        return Footprint(length=geometry.platform_length + NUM_OBSTACLES * (self.segment_length[1] + widest) + widest / 2,
                         half_width=self.half_width[1] + geometry.lateral_offset, length_param="segment_length")

    def max_depth(self) -> float:
        return self.depth[1]


@register_terrain_type("hurdle")
@dataclass
class HurdleTerrain(TerrainType):
    """EP's hurdles (``parkour_hurdle``): hurdles across a corridor.

    Args:
        height_low: ramp, lower bound of the hurdle height (m).
        height_high: ramp, upper bound of the hurdle height (m).
        thickness: ramp, hurdle size along x (m).
        spacing: range, distance between hurdles (m).
        half_width: range, half width of the hurdles (m).
    """

    height_low: Ramp = ramp_param((0.1, 0.2))
    height_high: Ramp = ramp_param((0.15, 0.4))
    thickness: Ramp = ramp_param((0.1, 0.4))
    spacing: Range = range_param((1.2, 2.2))
    half_width: Range = range_param((0.4, 0.8))

    def generate(self, tile: TileBuilder) -> TileLayout:
        ground_thickness = tile.geometry.ground_thickness
        tile.ground(0, tile.nx, 0, tile.ny, -ground_thickness)
        half_width = tile.uniform_cells(self.half_width)
        thickness = max(1, tile.cells(lerp(self.thickness, tile.difficulty)))
        height_range = tile.ramp_range(self.height_low, self.height_high)
        goals, heights = [tile.start_goal()], []
        x = tile.platform
        for _ in range(NUM_OBSTACLES):
            spacing = tile.uniform_cells(self.spacing)
            offset = tile.lateral()
            x += spacing
            height = tile.uniform(height_range)
            heights.append(height)
            yc = tile.mid + offset
            tile.slab(x - thickness // 2, x - thickness // 2 + thickness, yc - half_width, yc + half_width,
                      height, -ground_thickness)
            goals.append((x - spacing / 2, yc))
        goals.append((x + tile.uniform_cells(self.spacing), tile.mid))
        return tile.finish(goals, {"heights": heights, "thickness": thickness * tile.hs})

    def footprint(self, geometry: TileGeometry) -> Footprint:
        return Footprint(length=geometry.platform_length + NUM_OBSTACLES * self.spacing[1] + max(self.thickness),
                         half_width=self.half_width[1] + geometry.lateral_offset, length_param="spacing")


@register_terrain_type("pads")
@dataclass
class PadsTerrain(TerrainType):
    """EP's stepping pads (``parkour``): tilted pads over a pit, on alternating sides.

    A pad is a box rolled about x, so the side face under its raised edge leans out past
    the edge by ``thickness * sin(roll)``; that overhang must stay under half a cell,
    where the height map (the upper surface at cell centres) puts the drop to the pit, as
    EP's height-field pads have it (vertical walls at the pad's last cell,
    ``legged_gym/utils/terrain.py``, ``parkour_terrain``): 2.2 cm for 5 cm pads at the
    steepest default tilt (:meth:`check`).

    Args:
        length_low: ramp, lower bound of the pad length along x (m).
        length_high: ramp, upper bound of the pad length along x (m).
        width: pad size along y (m).
        thickness: thickness of a pad slab (m).
        gap_low: ramp, lower bound of the x gap between pads (m; may be negative: pads
            then overlap in x, as in EP).
        gap_high: ramp, upper bound of the x gap between pads (m).
        lateral_low: ramp, lower bound of the alternating lateral offset (m).
        lateral_high: ramp, upper bound of the alternating lateral offset (m).
        incline: ramp, height (m) of a pad's raised side edge above its centre (the
            opposite edge is as much below); the tilt alternates sign.
        pit_depth: range, depth of the pit under the pads (m).
    """

    length_low: Ramp = ramp_param((0.9, 0.6))
    length_high: Ramp = ramp_param((1.0, 0.8))
    width: float = positive_param(1.0)
    thickness: float = positive_param(0.05)
    gap_low: Ramp = ramp_param((-0.1, -0.1), signed=True)
    gap_high: Ramp = ramp_param((0.1, 0.4), signed=True)
    lateral_low: Ramp = ramp_param((0.2, 0.2))
    lateral_high: Ramp = ramp_param((0.3, 0.4))
    incline: Ramp = ramp_param((0.0, 0.25))
    pit_depth: Range = range_param((0.2, 1.0))

    def generate(self, tile: TileBuilder) -> TileLayout:
        depth = tile.uniform(self.pit_depth)
        tile.slab(0, tile.nx, 0, tile.ny, -depth, -depth - tile.geometry.ground_thickness)  # pit floor
        tile.ground(0, tile.platform, 0, tile.ny, -depth)
        length = tile.uniform_cells(tile.ramp_range(self.length_low, self.length_high))
        gap_range = tile.ramp_range(self.gap_low, self.gap_high)
        lateral_range = tile.ramp_range(self.lateral_low, self.lateral_high)
        incline = lerp(self.incline, tile.difficulty)
        side = 1 if tile.rng.integers(0, 2) else -1
        goals, pads = [tile.start_goal()], []
        x = tile.platform
        for _ in range(NUM_OBSTACLES):
            x0 = x + tile.cells(tile.uniform(gap_range))
            yc = tile.mid + side * tile.cells(tile.uniform(lateral_range))
            # EP alternates the side and the sense of the tilt, pad after pad
            tile.tilted_slab(x0, x0 + length, yc, 0.0, side * incline, self.width, self.thickness)
            goals.append((x0 + length / 2, yc))
            pads.append((x0 * tile.hs, (x0 + length) * tile.hs, yc * tile.hs, side * incline))
            x = x0 + length
            side = -side
        final = x + max(0, tile.cells(tile.uniform(gap_range)))
        tile.ground(final, tile.nx, 0, tile.ny, -depth)
        goals.append((final + tile.uniform_cells((1.0, 2.0)), tile.mid))
        return tile.finish(goals, {"length": length * tile.hs, "incline": incline, "depth": depth, "pads": pads})

    def footprint(self, geometry: TileGeometry) -> Footprint:
        longest = max(self.length_high)
        # the pads' own alternating offset replaces the grid's lateral offset
        return Footprint(length=geometry.platform_length + NUM_OBSTACLES * (longest + max(self.gap_high)) + longest,
                         half_width=max(self.lateral_high) + self.width / 2, length_param="length_high")

    def max_depth(self) -> float:
        return self.pit_depth[1]

    def check(self, geometry: TileGeometry) -> None:
        steepest = math.atan2(max(self.incline), self.width / 2)
        overhang = self.thickness * math.sin(steepest)
        if overhang >= geometry.horizontal_scale / 2:
            raise ConfigError(
                f"{self._label('thickness')} ({self.thickness}): at the steepest pad tilt"
                f" ({math.degrees(steepest):.1f} deg) the slab's side leans {overhang:.4f} m out past"
                f" the pad's edge, over the pit; it must stay under half a cell"
                f" (horizontal_scale / 2 = {geometry.horizontal_scale / 2}), e.g. thickness <"
                f" {geometry.horizontal_scale / 2 / max(math.sin(steepest), 1e-12):.4f}"
            )


@register_terrain_type("flat")
@dataclass
class FlatTerrain(TerrainType):
    """No obstacles: flat ground with goals along it (the "walking" tiles of ``TerrainGrid.is_flat``).

    Args:
        spacing: range, distance between goals (m).
    """

    spacing: Range = range_param((1.5, 2.4))

    def generate(self, tile: TileBuilder) -> TileLayout:
        tile.ground(0, tile.nx, 0, tile.ny, -tile.geometry.ground_thickness)
        goals = [tile.start_goal()]
        x = tile.platform
        for _ in range(NUM_OBSTACLES):
            step = tile.uniform_cells(self.spacing)
            x += step
            goals.append((x - step / 2, tile.mid + tile.lateral()))
        goals.append((x + tile.uniform_cells(self.spacing), tile.mid))
        return tile.finish(goals, {}, is_flat=True)

    def footprint(self, geometry: TileGeometry) -> Footprint:
        return Footprint(length=geometry.platform_length + NUM_OBSTACLES * self.spacing[1],
                         half_width=0.0 + geometry.lateral_offset, length_param="spacing")


BUILTIN_TERRAIN_TYPES: tuple[type[TerrainType], ...] = (
    BoxTerrain, StepTerrain, GapTerrain, HurdleTerrain, PadsTerrain, FlatTerrain,
)
"""The built-in types' classes, in the order of the default grid's columns."""

__all__ = [
    "BUILTIN_TERRAIN_TYPES",
    "BoxTerrain",
    "FlatTerrain",
    "GapTerrain",
    "HurdleTerrain",
    "PadsTerrain",
    "StepTerrain",
]
