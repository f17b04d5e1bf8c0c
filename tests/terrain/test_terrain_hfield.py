"""Rough tiles as height fields: one field per tile, switched per simulation by geom_dataid."""

import mujoco
import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import compile_tile, ray_heights

from parkour_torchrl.sim.backends.mujoco_batch import MujocoBatchBackend
from parkour_torchrl.terrain import TILE_FIELDS, TerrainConfig, TerrainGrid

BALL_RADIUS = 0.1
ROUGH = (0.02, 0.06)  # EP: terrain.height


@pytest.fixture(scope="module")
def rough() -> TerrainGrid:
    return TerrainGrid(TerrainConfig(num_rows=3, num_cols=6, roughness=ROUGH), seed=2)


def _compiled_fields(grid, model):
    geom_ids, bvh_rows = grid.pool_ids(model)
    return {name: getattr(model, name)[bvh_rows if name == "bvh_aabb" else geom_ids] for name in TILE_FIELDS}


def test_one_height_field_per_tile_with_its_ring(rough):
    spec = mujoco.MjSpec()
    names = rough.add_to_spec(spec, 1, 2)
    model = spec.compile()
    assert names == ["terrain_0"] and rough.pool_size == 1
    assert model.nhfield == 18 and model.geom("terrain_0").type == mujoco.mjtGeom.mjGEOM_HFIELD
    # the tile's 360 x 80 cells and 40 cells (2 m) of ring on every side
    assert (model.hfield_ncol == 440).all() and (model.hfield_nrow == 160).all()
    assert model.geom_dataid[model.geom("terrain_0").id] == 1 * 6 + 2


def test_height_field_vertices_are_the_height_map(rough):
    """The field's vertices, as MuJoCo stores them, are the map's cell centres over the tile and ring."""
    model = compile_tile(rough, 0, 0)
    hs = rough.horizontal_scale
    for row, col in [(0, 0), (1, 3), (2, 5)]:
        k = row * rough.num_cols + col
        nrow, ncol = model.hfield_nrow[k], model.hfield_ncol[k]
        data = model.hfield_data[model.hfield_adr[k]:model.hfield_adr[k] + nrow * ncol].reshape(nrow, ncol)
        low = rough.tile_model_fields([row], [col])["geom_pos"][0, 0, 2]
        heights = low + model.hfield_size[k, 2] * data.astype(np.float64)
        # the map's cells from 40 before the tile to 40 past it, 0 m (EP's border) off the grid
        padded = np.pad(rough.height_map.double().numpy(), 40)
        window = padded[row * 360:row * 360 + ncol, col * 80:col * 80 + nrow]
        np.testing.assert_allclose(heights, window.T, atol=1e-6)
        # and height_at reads them at the cell centres (float32 coordinates: 1e-4 m)
        xs = (row * 360 - 40 + np.arange(ncol) + 0.5) * hs
        ys = (col * 80 - 40 + np.arange(nrow) + 0.5) * hs
        grid_xy = np.stack(np.meshgrid(xs, ys, indexing="xy"), -1)  # (nrow = y, ncol = x, 2)
        np.testing.assert_allclose(heights, rough.height_at(torch.tensor(grid_xy)).double().numpy(), atol=1e-4)


@pytest.mark.parametrize("cfg", [
    TerrainConfig(num_rows=3, num_cols=6, roughness=ROUGH),
    # smooth height fields, and a perfectly flat one (data all 0)
    TerrainConfig(num_rows=2, num_cols=6, geometry="hfield"),
    TerrainConfig(num_rows=1, num_cols=1, types=("flat",), weights=(1,), geometry="hfield"),
])
def test_tile_fields_equal_a_model_compiled_at_that_tile(cfg):
    grid = TerrainGrid(cfg, seed=2)
    for row, col in {(0, 0), (grid.num_rows - 1, grid.num_cols - 1), (grid.num_rows // 2, grid.num_cols // 2)}:
        fields = grid.tile_model_fields([row], [col])
        for name, compiled in _compiled_fields(grid, compile_tile(grid, row, col)).items():
            np.testing.assert_allclose(fields[name][0], compiled, atol=1e-12, err_msg=f"{row, col} {name}")


def test_write_tile_fields_switches_each_simulations_height_field(rough):
    model = compile_tile(rough, 0, 0)
    backend = MujocoBatchBackend(model, 4, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    targets = [(2, 1), (1, 5), (0, 3)]
    rough.write_tile_fields(backend, [1, 2, 3], [t[0] for t in targets], [t[1] for t in targets])
    for sim, (row, col) in zip([0, 1, 2, 3], [(0, 0)] + targets):
        moved = _compiled_fields(rough, sims.get_model(sim))
        for name, compiled in _compiled_fields(rough, compile_tile(rough, row, col)).items():
            np.testing.assert_allclose(moved[name], compiled, atol=1e-12, err_msg=f"sim {sim} {name}")
        assert moved["geom_dataid"][0] == row * rough.num_cols + col


def test_ball_rests_on_its_own_simulations_rough_ground(rough):
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    rough.add_to_spec(spec, 0, 0)
    ball = spec.worldbody.add_body(name="ball", pos=[0, 0, 1])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[BALL_RADIUS, 0, 0], mass=1.0)
    backend = MujocoBatchBackend(spec.compile(), 2, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    flat_col = rough.col_types.index("flat")
    rough.write_tile_fields(backend, [1], [2], [flat_col])
    xy = rough.origins[2, flat_col, :2].double().numpy() + [3.0, 0.3]
    sims.reset()
    qpos = sims.bind("qpos")
    qpos[:, :3] = [*xy, 0.5]
    qpos[:, 3:7] = [1, 0, 0, 0]
    sims.forward()
    sims.step(nstep=750)  # 1.5 s
    z = sims.bind("qpos")[:, 2]
    rest = sims.bind("qpos")[1, :2]
    # sim 1 holds the rough flat tile: the ball rests on it, within its roughness of 0 m
    assert abs(z[1] - BALL_RADIUS) <= float(rough.roughness_heights[2, flat_col]) + 5e-3
    ground = rough.height_at(torch.tensor(rest)).item()
    assert z[1] >= ground + BALL_RADIUS - 5e-3  # on the surface, not through it
    # sim 0 holds tile (0, 0) far away: its ball falls to the safety floor
    assert z[0] < rough.cfg.safety_floor_z + BALL_RADIUS + 0.01


def test_batch_ray_casts_see_the_switched_field(rough):
    model = compile_tile(rough, 0, 0)
    backend = MujocoBatchBackend(model, 2, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    pads_col = rough.col_types.index("pads")
    rough.write_tile_fields(backend, [1], [2], [pads_col])
    rng = np.random.default_rng(0)
    xy = np.stack([2 * 18.0 + rng.uniform(-1.4, 19.4, 500), pads_col * 4.0 + rng.uniform(-1.4, 5.4, 500)], -1)
    dist, _ = sims.ray(np.concatenate([xy, np.full((len(xy), 1), 5.0)], -1), np.array([0.0, 0.0, -1.0]), ids=[1])
    np.testing.assert_allclose(5.0 - dist[0], rough.height_at(torch.tensor(xy)).double().numpy(), atol=1e-3)


def test_smooth_height_fields_hold_the_box_grids_map():
    cfg = TerrainConfig(num_rows=2, num_cols=6)
    boxes, fields = TerrainGrid(cfg, seed=0), TerrainGrid(cfg.replace(geometry="hfield"), seed=0)
    assert torch.equal(boxes.height_map, fields.height_map) and (fields.roughness_heights == 0).all()
    model = compile_tile(fields, 1, 4)  # pads at d = 1
    rng = np.random.default_rng(3)
    xy = np.stack([18.0 + rng.uniform(0, 18, 400), 16.0 + rng.uniform(0, 4, 400)], -1)
    hs = fields.horizontal_scale
    centres = (np.floor(xy / hs) + 0.5) * hs
    np.testing.assert_allclose(ray_heights(model, centres)[0], boxes.height_at(torch.tensor(centres)).numpy(),
                               atol=1e-3)


def test_box_pools_carry_no_height_field(grid):
    fields = grid.tile_model_fields([0, 5], [1, 7])
    assert (fields["geom_dataid"] == -1).all() and not grid.uses_hfield


def test_pool_ids_refuses_a_height_field_added_before_the_grids(rough):
    spec = mujoco.MjSpec()
    other = spec.add_hfield(name="mine", nrow=2, ncol=2, size=[1, 1, 1, 0.1])
    other.userdata = [0.0, 0.0, 0.0, 1.0]
    rough.add_to_spec(spec)
    with pytest.raises(ValueError, match="height field"):
        rough.pool_ids(spec.compile())


def test_paper_scale_grid_with_roughness_is_one_model_of_400_fields():
    """EP's 10 x 40 grid, roughened: 400 fields of 440 x 160 vertices, one model.

    Its build time is a figure of ``python -m parkour_torchrl.benchmarks.terrain``, not of a test.
    """
    cfg = TerrainConfig.paper(types=("pads", "hurdle", "flat", "step", "gap"), weights=(0.2,) * 5, roughness=ROUGH)
    grid = TerrainGrid(cfg, seed=0)
    spec = mujoco.MjSpec()
    grid.add_to_spec(spec)
    model = spec.compile()
    fields = grid.tile_model_fields([9], [39])
    assert model.nhfield == 400 and model.nhfielddata == 400 * 440 * 160
    assert fields["geom_dataid"][0, 0] == 399
