"""examples/custom_terrain_type.py: a terrain type defined outside the package changes what ParkourEnv does."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "custom_terrain_type.py"


@pytest.fixture(scope="module")
def example():
    name = "custom_terrain_type_example"
    spec = importlib.util.spec_from_file_location(name, EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve the module's annotations through sys.modules
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(name, None)


@pytest.fixture(scope="module")
def envs(example):
    return example.env_comparison(steps=20)


def test_the_type_is_registered_from_the_users_file(example):
    from parkour_torchrl.terrain import registered_terrain_types, terrain_type_class

    assert "descent" in registered_terrain_types()
    assert terrain_type_class("descent") is example.DescentTerrain
    assert example.DescentTerrain.__module__ == "custom_terrain_type_example"  # not the package's


def test_grid_builds_its_tiles_beside_built_in_ones(example):
    summary = example.grid_summary()
    assert summary["col_types"] == ("descent", "flat")
    # the default height ramp (0.15, 0.45) at difficulties 0 and 1, read back from the height map
    torch.testing.assert_close(summary["plateau"], torch.tensor([0.15, 0.45]), atol=1e-6, rtol=0)
    assert summary["heights"] == pytest.approx([0.15, 0.45])


def test_env_simulations_hold_the_type_and_its_config_from_a_dict(envs):
    descent, flat = envs["descent"], envs["flat"]
    assert sorted(set(descent["rows"].tolist())) == [0, 1]  # the curriculum's tiles of both rows
    # type_configs {"descent": {"height": [0.2, 0.4]}} reached the env through its terrain dict
    expected = 0.2 + 0.2 * descent["rows"].double()
    torch.testing.assert_close(descent["spawn_z"], expected, atol=1e-6, rtol=0)
    # MuJoCo's own ray cast in each simulation's model lands on that plateau, moved there per simulation
    torch.testing.assert_close(descent["ray_z"], expected, atol=1e-3, rtol=0)
    torch.testing.assert_close(flat["ray_z"], torch.zeros(4, dtype=torch.float64), atol=1e-3, rtol=0)


def test_robots_stand_on_it_and_see_its_drop(envs):
    descent, flat = envs["descent"], envs["flat"]
    # the same robots, commands and actions: standing on the plateau lifts each base by its height
    torch.testing.assert_close(descent["base_z"] - flat["base_z"], descent["spawn_z"], atol=0.02, rtol=0)
    assert (flat["base_z"] > 0.2).all()  # standing, not fallen
    # the 1.5 m plateau ends within the scandots' reach: they see the drop that flat ground lacks
    assert (descent["scandots"].amax(-1) > flat["scandots"].amax(-1) + 0.05).all()
