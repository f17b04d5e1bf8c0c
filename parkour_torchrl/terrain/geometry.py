"""What a terrain type sees of the grid: one tile's geometry, and the numbers every tile shares.

A :class:`~parkour_torchrl.terrain.terrain_type.TerrainType` builds its tile and bounds
its course from a :class:`TileGeometry` (tile and cell size, start platform, spawn
point, goal margin, ground thickness, lateral offset), not from the whole
:class:`~parkour_torchrl.terrain.TerrainConfig`, as mjlab's sub-terrain functions see
their difficulty, size and random generator only.
"""

from __future__ import annotations

from dataclasses import dataclass

NUM_GOALS: int = 8
"""Goals per tile: the start, one per obstacle (6), the final goal."""
NUM_OBSTACLES: int = NUM_GOALS - 2
"""Obstacles (and so goals between the start and the final one) per tile."""

Ramp = tuple[float, float]
Range = tuple[float, float]


def lerp(ramp: Ramp, difficulty: float) -> float:
    """Value of ``ramp`` at ``difficulty`` (linear between its two ends).

    Examples:
        >>> lerp((0.12, 0.48), 0.5)
        0.3
    """
    return ramp[0] + (ramp[1] - ramp[0]) * difficulty


@dataclass(frozen=True)
class TileGeometry:
    """The geometry of one tile of a grid, in metres: what a terrain type builds on.

    Attributes:
        tile_length, tile_width: the tile's size along x (the course) and y.
        horizontal_scale: the height map's cell size; box edges snap to it.
        platform_length: the flat start platform along x.
        spawn_x: the spawn point along x from the tile start, on the platform.
        final_margin: the final goal lies at least this far before the tile end.
        ground_thickness: the thickness of ground slabs below ``z = 0``.
        lateral_offset: obstacle corridors are offset in y by ``u[-o, o]``.

    Examples:
        >>> from parkour_torchrl.terrain import TerrainConfig
        >>> TerrainConfig().tile_geometry.tile_length
        18.0
    """

    tile_length: float
    tile_width: float
    horizontal_scale: float
    platform_length: float
    spawn_x: float
    final_margin: float
    ground_thickness: float
    lateral_offset: float


__all__ = ["NUM_GOALS", "NUM_OBSTACLES", "Ramp", "Range", "TileGeometry", "lerp"]
