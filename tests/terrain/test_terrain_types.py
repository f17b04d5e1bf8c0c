"""Terrain types: the registry, a type defined here working in the grid, height map, pool and curriculum, and
the built-in types' configs in every spelling TerrainConfig takes."""

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import map_errors, simulation_models

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain import (
    TERRAIN_TYPES,
    BoxTerrain,
    Curriculum,
    Footprint,
    GapTerrain,
    Ramp,
    TerrainConfig,
    TerrainGrid,
    TerrainType,
    lerp,
    make_tile,
    ramp_param,
    register_terrain_type,
    registered_terrain_types,
    terrain_type_class,
)


@register_terrain_type("test_pillars")
@dataclass
class Pillars(TerrainType):
    """Six square pillars to climb over, one per goal, height by difficulty."""

    height: Ramp = ramp_param((0.1, 0.3))
    size: float = 0.6  # not declared with a *_param helper: the type's own to check

    def generate(self, tile):
        bottom = -tile.geometry.ground_thickness
        tile.ground(0, tile.nx, 0, tile.ny, bottom)
        top, side = lerp(self.height, tile.difficulty), tile.cells(self.size)
        goals, x = [tile.start_goal()], tile.platform
        for _ in range(6):
            x += tile.uniform_cells((1.0, 1.4))
            yc = tile.mid + tile.lateral()
            tile.slab(x, x + side, yc - side // 2, yc + side // 2, top, bottom)
            goals.append((x + side / 2, yc))
            x += side
        goals.append((x + tile.cells(1.0), tile.mid))
        return tile.finish(goals, {"height": top})

    def footprint(self, geometry):
        return Footprint(length=geometry.platform_length + 6 * (1.4 + self.size) + 1.0,
                         half_width=self.size / 2 + geometry.lateral_offset, length_param="size")


def _pillar_grid(**changes) -> TerrainGrid:
    cfg = TerrainConfig(num_rows=2, num_cols=3, types=("test_pillars", "flat"), weights=(2, 1), **changes)
    return TerrainGrid(cfg, seed=0)


def test_registry_holds_the_built_in_types_under_their_names():
    assert registered_terrain_types()[:6] == TERRAIN_TYPES == ("box", "step", "gap", "hurdle", "pads", "flat")
    for name in TERRAIN_TYPES:
        assert terrain_type_class(name).name == name
    assert terrain_type_class("test_pillars") is Pillars
    with pytest.raises(ConfigError, match="'lava' is unknown.*test_pillars"):
        terrain_type_class("lava")


def test_a_type_of_ones_own_builds_height_map_goals_and_pool():
    grid = _pillar_grid()
    assert grid.col_types == ("test_pillars", "test_pillars", "flat")
    for row, top in enumerate((0.1, 0.3)):
        tops = grid.layouts[row][0].tops()
        assert tops.max() == pytest.approx(top)
        # the goals on the pillars read the pillar top from the height map
        np.testing.assert_allclose(grid.goals[row, 0, 1:7, 2].numpy(), top, atol=1e-5)
    assert not grid.is_flat[:, 0].any() and grid.is_flat[:, 2].all()
    # every simulation moved to a pillar tile holds what its height map reads (MuJoCo's own rays)
    tiles = [(0, 0), (1, 1)]
    for (row, col), model in zip(tiles, simulation_models(grid, tiles)):
        tile = grid.layouts[row][col]
        xy = tile.centers[1:, :2] + [row * grid.cfg.tile_length, col * grid.cfg.tile_width]  # pillar centres
        errors, away = map_errors(grid, model, xy)
        assert away.all() and errors.max() < 1e-3
    assert grid.pool_size >= 7  # the ground and six pillars


def test_a_type_of_ones_own_follows_the_seed_and_the_curriculum():
    a, b = _pillar_grid(), _pillar_grid()
    assert torch.equal(a.height_map, b.height_map)
    other = TerrainGrid(a.cfg, seed=1)
    assert not torch.equal(a.height_map, other.height_map)
    # its tiles' own streams: the same draws as make_tile with the grid's seeding
    tile = make_tile(a.cfg, "test_pillars", 1.0, np.random.default_rng([0, 1, 1]))
    np.testing.assert_array_equal(tile.centers, a.layouts[1][1].centers)
    # the curriculum promotes an env from row 0 to row 1, which is a taller pillar tile
    curriculum = Curriculum(a.num_rows, a.num_cols)
    new_row = curriculum.update(torch.tensor([0]), torch.tensor([100.0]), torch.tensor([0.5]))
    assert a.layouts[int(new_row)][0].tops().max() > a.layouts[0][0].tops().max()


def test_type_configs_spellings_agree():
    as_instance = TerrainConfig(types=("box", "flat"), weights=(1, 1),
                                type_configs={"box": BoxTerrain(height=(0.1, 0.2))})
    as_dict = TerrainConfig(types=("box", "flat"), weights=(1, 1), type_configs={"box": {"height": [0.1, 0.2]}})
    assert as_instance == as_dict
    assert list(as_dict.type_configs) == ["box", "flat"]  # every type of the grid, defaults where not given
    changed = as_dict.replace(type_configs={"box": {"height": (0.2, 0.3)}}, num_rows=2)
    assert changed.type_configs["box"].height == (0.2, 0.3) and changed.num_rows == 2
    assert as_dict.type_configs["box"].height == (0.1, 0.2)
    # a type outside the grid's types keeps its defaults for reading
    assert TerrainConfig(types=("gap",), weights=(1,)).type_config("box").height == (0.12, 0.48)


def test_a_type_parameter_is_set_in_type_configs_only():
    # the built-in types' former flat names (box_height=...) are not TerrainConfig settings
    with pytest.raises(TypeError, match="box_height"):
        TerrainConfig(box_height=(0.1, 0.2))
    with pytest.raises(AttributeError, match="box_height"):
        TerrainConfig().box_height
    assert not hasattr(TerrainConfig, "box_height_at")
    with pytest.raises(ConfigError, match="^terrain: .*'gap_width'$"):
        from parkour_torchrl.envs import ParkourEnv

        ParkourEnv(2, terrain={"gap_width": (0.2, 0.5)}, num_threads=1)


def test_one_type_under_two_names_with_two_configs():
    cfg = TerrainConfig(num_rows=2, num_cols=2, types=("box", "tall_box"), weights=(1, 1),
                        type_configs={"tall_box": {"type": "box", "height": [0.4, 0.6]}})
    assert isinstance(cfg.type_configs["tall_box"], BoxTerrain)
    grid = TerrainGrid(cfg, seed=0)
    assert grid.col_types == ("box", "tall_box")
    assert grid.layouts[1][0].tops().max() == pytest.approx(0.48)
    assert grid.layouts[1][1].tops().max() == pytest.approx(0.6)
    assert grid.layouts[1][1].terrain_type == "tall_box"


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"types": ("box", "lava"), "weights": (1, 1)}, r"TerrainConfig.types: terrain type 'lava' is unknown"),
        ({"type_configs": {"box": {"heigth": [0.1, 0.2]}}}, r"type_configs\['box'\].*heigth"),
        ({"type_configs": {"box": {"height": [0.3, -0.1]}}}, r"^box.height must not be negative"),
        ({"type_configs": {"box": 0.3}}, r"type_configs\['box'\] must be a TerrainType"),
        ({"type_configs": {"x": {"type": "lava"}}}, r"'lava' is unknown"),
        ({"type_configs": [("box", {})]}, r"type_configs must map"),
        # the pillars' worst case needs 2.5 + 6 x (1.4 + 2.0) + 1 = 23.9 m of an 18 m tile
        ({"types": ("test_pillars",), "weights": (1,), "type_configs": {"test_pillars": {"size": 2.0}}},
         r"test_pillars.size: the worst-case 'test_pillars' course is 23.90 m"),
        ({"types": ("test_pillars",), "weights": (1,), "tile_width": 1.0}, r"too narrow for the 'test_pillars'"),
    ],
)
def test_bad_type_configuration_names_it(changes, message):
    with pytest.raises(ConfigError, match=message):
        TerrainConfig(**changes)


def test_registration_is_checked():
    class NotADataclass(TerrainType):
        def generate(self, tile):
            raise NotImplementedError

        def footprint(self, geometry):
            raise NotImplementedError

    with pytest.raises(ConfigError, match="must be a dataclass"):
        register_terrain_type("test_not_a_dataclass", NotADataclass)
    with pytest.raises(ConfigError, match="not a subclass of TerrainType"):
        register_terrain_type("test_plain", dataclass(type("Plain", (), {})))
    with pytest.raises(ConfigError, match="'box' is already parkour_torchrl.terrain.builtin_types.BoxTerrain"):
        register_terrain_type("box", dataclass(NotADataclass))
    with pytest.raises(ConfigError, match="non-empty string"):
        register_terrain_type("")

    @dataclass
    class NoFootprint(TerrainType):
        def generate(self, tile):
            raise NotImplementedError

    with pytest.raises(TypeError, match="abstract method.*footprint"):
        NoFootprint()
    # the same class registered again (a module imported twice) replaces itself
    assert register_terrain_type("test_pillars", Pillars) is Pillars


def test_a_type_whose_boxes_overrun_its_footprint_is_refused_by_the_grid():
    @dataclass
    class Overrun(Pillars):
        def footprint(self, geometry):  # claims to fit
            return Footprint(length=geometry.platform_length, half_width=0.0)

        def generate(self, tile):
            layout = super().generate(tile)
            layout.centers[1, 1] = -1.0  # a pillar off the tile's side
            return layout

    cfg = TerrainConfig(num_rows=1, num_cols=1, types=("overrun",), weights=(1,), type_configs={"overrun": Overrun()})
    with pytest.raises(ValueError, match="outside"):
        TerrainGrid(cfg)


def test_type_configs_are_dataclasses_with_checked_parameters():
    box = BoxTerrain(height=[0.1, 0.2])  # a yaml list
    assert box.height == (0.1, 0.2)
    assert dataclasses.replace(box, spacing=(1.0, 1.0)).spacing == (1.0, 1.0)
    with pytest.raises(ConfigError, match=r"^box.spacing must be \(low, high\)"):
        BoxTerrain(spacing=(1.2, 0.8))
    with pytest.raises(ConfigError, match=r"^pads.width must be a positive number"):
        terrain_type_class("pads")(width=0.0)
    with pytest.raises(ConfigError, match=r"test_pillars.height must not be negative"):
        Pillars(height=(-0.1, 0.2))
