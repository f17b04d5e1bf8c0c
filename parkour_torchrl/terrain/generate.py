"""Building a grid's tiles from its config: each tile's layout, and EP's roughness noise over it.

:func:`make_tile` runs a terrain type's generator on a fresh
:class:`~parkour_torchrl.terrain.tiles.TileBuilder` of the config's tile geometry;
:func:`roughness_field` draws one tile's noise. :class:`~parkour_torchrl.terrain.TerrainGrid`
calls both for every tile, each with the tile's own random stream.
"""

from __future__ import annotations

import math

import numpy as np

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain.config import TerrainConfig
from parkour_torchrl.terrain.tiles import TileBuilder, TileLayout


def roughness_field(cfg: TerrainConfig, rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """EP's roughness of one tile: its drawn height and the noise at the tile's cells.

    As EP's ``Terrain.add_roughness`` with Isaac Gym's ``terrain_utils.random_uniform_terrain``
    (``legged_gym/utils/terrain.py``): a height ``h ~ u[cfg.roughness]``; on a grid of
    ``floor(size / roughness_scale)`` samples per axis spread over the tile, values uniform
    over the multiples of ``roughness_step`` in ``[-h, h]`` (``h`` rounded down to a
    multiple, as EP's integer units are); linear interpolation to the
    ``tile_length / horizontal_scale`` x ``tile_width / horizontal_scale`` cells (both grids
    spanning the tile from its first to its last sample); rounded to ``roughness_step``.

    Returns:
        ``(h, noise)``: the drawn height (m) and the (nx, ny) noise (m), x along the
        course, every value a multiple of ``roughness_step`` within ``[-h, h]``.

    Examples:
        >>> import numpy as np
        >>> from parkour_torchrl.terrain import TerrainConfig
        >>> cfg = TerrainConfig(roughness=(0.02, 0.06))
        >>> h, noise = roughness_field(cfg, np.random.default_rng(0))
        >>> noise.shape, bool(np.abs(noise).max() <= h), 0.02 <= h <= 0.06
        ((360, 80), True, True)
    """
    step = cfg.roughness_step
    height = float(rng.uniform(cfg.roughness[0], cfg.roughness[1]))
    levels = int(math.floor(height / step + 1e-9))
    nx = int(round(cfg.tile_length / cfg.horizontal_scale))
    ny = int(round(cfg.tile_width / cfg.horizontal_scale))
    mx = max(2, int(cfg.tile_length / cfg.roughness_scale + 1e-9))
    my = max(2, int(cfg.tile_width / cfg.roughness_scale + 1e-9))
    coarse = rng.integers(-levels, levels + 1, (mx, my)).astype(np.float64)
    fine = _resample(_resample(coarse, nx, axis=0), ny, axis=1)
    return height, np.rint(fine) * step


def _resample(values: np.ndarray, n: int, axis: int) -> np.ndarray:
    """Linear interpolation of ``values`` along ``axis`` from its samples to ``n`` points.

    Both sets of points are evenly spread from the first to the last, as ``np.linspace``
    over the same span (EP's ``interp2d`` of the downsampled grid).
    """
    m = values.shape[axis]
    position = np.linspace(0.0, m - 1.0, n)
    low = np.minimum(np.floor(position).astype(np.int64), m - 2)
    weight = position - low
    values = np.moveaxis(values, axis, 0)
    shape = (n,) + (1,) * (values.ndim - 1)
    out = values[low] * (1 - weight).reshape(shape) + values[low + 1] * weight.reshape(shape)
    return np.moveaxis(out, 0, axis)


def make_tile(cfg: TerrainConfig, terrain_type: str, difficulty: float,
              rng: np.random.Generator) -> TileLayout:
    """Generate one tile of ``terrain_type`` (a type of ``cfg``, or any registered one) at ``difficulty`` in [0, 1].

    Examples:
        >>> import numpy as np
        >>> from parkour_torchrl.terrain import TerrainConfig
        >>> tile = make_tile(TerrainConfig(), "box", 5 / 9, np.random.default_rng(0))
        >>> round(float(tile.tops().max()), 3)
        0.32
    """
    if not 0.0 <= difficulty <= 1.0:
        raise ConfigError(f"difficulty must be in [0, 1], got {difficulty}")
    layout = cfg.type_config(terrain_type).generate(TileBuilder(cfg.tile_geometry, rng, difficulty, terrain_type))
    if not isinstance(layout, TileLayout):
        raise TypeError(f"terrain type {terrain_type!r}: generate must return a TileLayout, got {type(layout).__name__}")
    layout.terrain_type = terrain_type  # the grid's name for it, whatever the generator wrote
    return layout


__all__ = ["make_tile", "roughness_field"]
