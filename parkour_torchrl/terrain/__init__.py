"""Procedural parkour terrain: tiles of boxes in MuJoCo, height map, goals, curriculum.

A :class:`TerrainGrid` holds ``num_rows`` difficulty levels (``d = row / (rows - 1)``)
by ``num_cols`` columns of terrain types, tiles of 18 m (x, the course) by 4 m, each
with a 2.5 m start platform and 8 goals (start, one per obstacle, final). Figures of
the default :class:`TerrainConfig` (EP = Extreme Parkour, ``legged_gym/utils/terrain.py``):

- ``box``: boxes to climb onto and off, 0.12 m (d = 0) to 0.48 m (d = 1); with 10
  rows, row 5 gives the paper's 0.32 m box.
- ``step``: EP's steps, three rises up then three down, rise 0.10 m to 0.45 m.
- ``gap``: gaps across a walkway over a pit (depth u[0.2, 1] m), 0.10 m to 0.80 m.
- ``hurdle``: hurdles across a corridor, height u[0.10, 0.15] m to u[0.20, 0.40] m.
- ``pads``: pads over a pit (depth u[0.2, 1] m) on alternating sides, length
  u[0.9, 1.0] m and flat at d = 0, u[0.6, 0.8] m with edges +-0.25 m at d = 1.
- ``flat``: no obstacles (the "walking" class of ``grid.is_flat``).

Each simulation carries only its own tile and the world within ``ring_width`` (2 m)
of it, as a fixed pool of ``grid.pool_size`` boxes (35 for the default grid: a tile's
own 9 and its neighbours'), so that the height map is true wherever a scandot lands,
and moves to another tile with :meth:`TerrainGrid.write_tile_fields`. Off the grid
lies EP's flat border at 0 m. With EP's roughness (``TerrainConfig(roughness=(0.02,
0.06))``: every tile, obstacles included, roughened by noise of u[0.02, 0.06] m at a
7.5 cm scale) the tile and its ring are one MuJoCo height field instead, one per tile
in the model, and a simulation moves by switching its height-field geom's
``geom_dataid``.
Every terrain type, built in or the user's own, is one dataclass subclass of
:class:`TerrainType` (its parameters, its generator, its worst-case footprint) registered
by name with :func:`register_terrain_type`; :class:`TerrainConfig` holds the grid-level
settings and ``type_configs``, the config of each type (``examples/custom_terrain_type.py``
defines one outside the package).

Public API::

    from parkour_torchrl.terrain import (
        TerrainConfig, TerrainGrid, TileLayout, Curriculum, make_box_course, TERRAIN_TYPES,
        TerrainType, Footprint, TileBuilder, TileGeometry, register_terrain_type, ramp_param, range_param,
    )
    grid = TerrainGrid(TerrainConfig(), seed=0)
    spec = go2_spec(); grid.add_to_spec(spec)           # the env's model: robot + pool
    grid.write_tile_fields(sim, sim_ids, rows, cols)    # per-simulation tile (a SimBackend), at reset
    grid.height_at(xy), grid.edge_at(xy)                # batched torch look-ups
    curriculum = Curriculum(grid.num_rows, grid.num_cols)
    course = make_box_course(0.32)                      # the box benchmark, course.box_extent

    @register_terrain_type("my_type")                   # a type of your own
    @dataclass
    class MyTerrain(TerrainType):
        height: Ramp = ramp_param((0.1, 0.3))
        def generate(self, tile: TileBuilder) -> TileLayout: ...
        def footprint(self, geometry: TileGeometry) -> Footprint: ...
    TerrainConfig(types=("my_type", "flat"), weights=(1, 1), type_configs={"my_type": {"height": [0.1, 0.4]}})

``python -m parkour_torchrl.benchmarks.terrain`` measures what the terrain costs a
simulation; ``examples/render_terrain.py`` draws the grid.
"""

# first: importing the built-in types registers them, before any config names one
from parkour_torchrl.terrain.builtin_types import (  # isort: skip
    BoxTerrain,
    FlatTerrain,
    GapTerrain,
    HurdleTerrain,
    PadsTerrain,
    StepTerrain,
)
from parkour_torchrl.terrain.config import TERRAIN_TYPES, TerrainConfig
from parkour_torchrl.terrain.course import BoxCourse, make_box_course
from parkour_torchrl.terrain.curriculum import Curriculum
from parkour_torchrl.terrain.generate import make_tile, roughness_field
from parkour_torchrl.terrain.geometry import NUM_GOALS, NUM_OBSTACLES, Ramp, Range, TileGeometry, lerp
from parkour_torchrl.terrain.grid import TerrainGrid
from parkour_torchrl.terrain.pool import TILE_FIELDS
from parkour_torchrl.terrain.terrain_type import (
    Footprint,
    TerrainType,
    positive_param,
    ramp_param,
    range_param,
    register_terrain_type,
    registered_terrain_types,
    terrain_type_class,
)
from parkour_torchrl.terrain.tiles import TileBuilder, TileLayout

__all__ = [
    "TERRAIN_TYPES",
    "NUM_GOALS",
    "NUM_OBSTACLES",
    "TILE_FIELDS",
    "TerrainConfig",
    "TerrainGrid",
    "TileLayout",
    "TileBuilder",
    "TileGeometry",
    "make_tile",
    "roughness_field",
    "Curriculum",
    "BoxCourse",
    "make_box_course",
    "TerrainType",
    "Footprint",
    "Ramp",
    "Range",
    "lerp",
    "ramp_param",
    "range_param",
    "positive_param",
    "register_terrain_type",
    "registered_terrain_types",
    "terrain_type_class",
    "BoxTerrain",
    "StepTerrain",
    "GapTerrain",
    "HurdleTerrain",
    "PadsTerrain",
    "FlatTerrain",
]
