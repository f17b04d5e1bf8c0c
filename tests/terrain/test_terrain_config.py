import pytest

from parkour_torchrl.terrain import TERRAIN_TYPES, TerrainConfig


def test_default_and_paper_grid_sizes():
    cfg = TerrainConfig()
    assert (cfg.num_rows, cfg.num_cols) == (10, 10)
    assert set(cfg.column_types()) == set(TERRAIN_TYPES)
    paper = TerrainConfig.paper()
    assert (paper.num_rows, paper.num_cols) == (10, 40)
    counts = {t: paper.column_types().count(t) for t in TERRAIN_TYPES}
    # EP's five groups of 0.2 each, with steps and boxes sharing one group
    assert counts == {"box": 4, "step": 4, "gap": 8, "hurdle": 8, "pads": 8, "flat": 8}


def test_columns_follow_weights():
    cfg = TerrainConfig(num_cols=4, types=("gap", "flat"), weights=(3.0, 1.0))
    assert cfg.column_types() == ("gap", "gap", "gap", "flat")
    cfg = TerrainConfig(num_cols=3, types=("box", "hurdle"), weights=(0.0, 1.0))
    assert cfg.column_types() == ("hurdle",) * 3


def test_paper_box_height_is_row_five_of_ten():
    cfg = TerrainConfig()
    heights = [round(cfg.type_config("box").height_at(cfg.difficulty(r)), 6) for r in range(cfg.num_rows)]
    assert heights.index(0.32) == 5
    assert heights[-1] >= 0.45
    assert heights == sorted(heights)


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"types": ("box", "lava")}, "types"),
        ({"types": ()}, "types"),
        ({"types": ("box", "box"), "weights": (1, 1)}, "types"),
        ({"num_rows": 0}, "num_rows"),
        ({"num_cols": -2}, "num_cols"),
        ({"num_rows": 2.5}, "num_rows"),
        ({"weights": (0, 0, 0, 0, 0, 0)}, "weights"),
        ({"weights": (1, -1, 1, 1, 1, 1)}, "weights"),
        ({"weights": (1, 1)}, "weights"),
        ({"tile_length": -18.0}, "tile_length"),
        ({"tile_width": 0.0}, "tile_width"),
        ({"horizontal_scale": -0.05}, "horizontal_scale"),
        ({"tile_length": 18.03}, "tile_length"),
        ({"roughness": -0.01}, "roughness"),
        ({"roughness": (0.06, 0.02)}, "roughness"),
        ({"roughness": (0.02, 0.04, 0.06)}, "roughness"),
        ({"roughness": (0.02, float("nan"))}, "roughness"),
        ({"roughness": (0.02, 0.06), "geometry": "boxes"}, "roughness"),
        ({"geometry": "mesh"}, "geometry"),
        ({"roughness_scale": 0.0}, "roughness_scale"),
        ({"roughness_scale": 0.03}, "roughness_scale"),  # finer than the 5 cm cells
        ({"roughness_step": -0.005}, "roughness_step"),
        ({"type_configs": {"box": {"height": (-0.1, 0.4)}}}, "box.height"),
        ({"type_configs": {"box": {"length": (1.2, 0.8)}}}, "box.length"),
        ({"type_configs": {"gap": {"depth": (0.2,)}}}, "gap.depth"),
        ({"type_configs": {"pads": {"width": -1.0}}}, "pads.width"),
        ({"type_configs": {"hurdle": {"spacing": (3.0, 4.0)}}}, "hurdle.spacing"),
        ({"tile_width": 1.0}, "tile_width"),
        ({"spawn_x": 3.0}, "spawn_x"),
        ({"edge_dilation": -1}, "edge_dilation"),
        ({"safety_floor_z": -0.5}, "safety_floor_z"),
        ({"ring_width": -1.0}, "ring_width"),
        # a 10 cm pad tilted 26.6 deg leans 4.5 cm out over the pit, past half a cell
        ({"type_configs": {"pads": {"thickness": 0.1}}}, "pads.thickness"),
        ({"type_configs": {"pads": {"incline": (0.0, 0.5)}}}, "pads.thickness"),
    ],
)
def test_bad_configuration_names_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        TerrainConfig(**changes)


def test_roughness_defaults_and_geometry():
    cfg = TerrainConfig()
    assert cfg.roughness == (0.0, 0.0) and not cfg.rough and not cfg.uses_hfield
    # EP: legged_robot_config.py terrain.height, downsampled_scale, vertical_scale
    assert (cfg.roughness_scale, cfg.roughness_step) == (0.075, 0.005)
    assert TerrainConfig(roughness=0.04).roughness == (0.04, 0.04)  # one number: u[h, h]
    assert TerrainConfig(roughness=[0.02, 0.06]).roughness == (0.02, 0.06)  # a yaml list
    rough = TerrainConfig(roughness=(0.02, 0.06))
    assert rough.rough and rough.uses_hfield  # rough ground is a height field
    assert TerrainConfig(roughness=(0.02, 0.06), geometry="hfield").uses_hfield
    assert TerrainConfig(geometry="hfield").uses_hfield and not TerrainConfig(geometry="hfield").rough
    assert not TerrainConfig(geometry="boxes").uses_hfield
    with pytest.raises(TypeError):
        TerrainConfig(roughness_patch=0.5)  # the box patches are gone


def test_single_row_has_difficulty_zero():
    assert TerrainConfig(num_rows=1).difficulty(0) == 0.0
    assert TerrainConfig(num_rows=3).difficulty(2) == 1.0


def test_zero_weight_type_gets_no_column_at_any_grid_size():
    cfg = TerrainConfig(num_cols=1000, types=("gap", "hurdle", "box"), weights=(0.3, 0.7, 0.0))
    types = cfg.column_types()
    assert "box" not in types and abs(types.count("gap") - 300) <= 1


def test_weights_default_to_eps_shares_for_the_builtin_types_and_equal_shares_otherwise():
    from parkour_torchrl.terrain.config import DEFAULT_WEIGHTS

    assert TerrainConfig().weights == DEFAULT_WEIGHTS
    cfg = TerrainConfig(num_cols=4, types=("gap", "flat"))
    assert cfg.weights == (1.0, 1.0)
    assert cfg.column_types() == ("gap", "gap", "flat", "flat")
