"""One tile per simulation: the fixed geom pool and the per-simulation tile move."""

import mujoco
import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import compile_tile
from mujoco import batch as mjb

from parkour_torchrl.terrain import TILE_FIELDS, TerrainConfig, TerrainGrid

BALL_RADIUS = 0.1


def _spec_with_ball(grid, row, col):
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    grid.add_to_spec(spec, row, col)
    ball = spec.worldbody.add_body(name="ball", pos=[0, 0, 1])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[BALL_RADIUS, 0, 0], mass=1.0)
    return spec


def test_every_tile_emits_the_same_small_pool(grid):
    P = grid.pool_size
    assert P == 9  # gaps and pads: pit floor, start, 6 pieces, final platform
    rows, cols = np.meshgrid(np.arange(grid.num_rows), np.arange(grid.num_cols), indexing="ij")
    geoms = grid.tile_geoms(rows.ravel(), cols.ravel())
    assert geoms["pos"].shape == geoms["size"].shape == (grid.num_rows * grid.num_cols, P, 3)
    assert geoms["quat"].shape == (grid.num_rows * grid.num_cols, P, 4)
    assert (geoms["size"] > 0).all()
    np.testing.assert_allclose(np.linalg.norm(geoms["quat"], axis=-1), 1.0)
    # unused slots are parked below the safety floor, out of reach
    tops = geoms["pos"][..., 2] + geoms["size"][..., 2]
    parked = tops < grid.cfg.safety_floor_z
    assert parked.any() and (geoms["pos"][parked][:, 2] < grid.cfg.safety_floor_z - 10).all()
    # used slots stay on their own tile
    used = ~parked
    lo = geoms["pos"][..., :2] - geoms["size"][..., :2]
    tile_x0 = (rows.ravel() * grid.cfg.tile_length)[:, None]
    tile_y0 = (cols.ravel() * grid.cfg.tile_width)[:, None]
    assert (lo[..., 0][used] >= np.broadcast_to(tile_x0, used.shape)[used] - 1e-6).all()
    assert (lo[..., 1][used] >= np.broadcast_to(tile_y0, used.shape)[used] - 0.1).all()


def test_add_to_spec_names_pool_and_floor(grid):
    spec = mujoco.MjSpec()
    names = grid.add_to_spec(spec, 3, 2)
    model = spec.compile()
    assert names == [f"terrain_{i}" for i in range(grid.pool_size)]
    assert model.ngeom == grid.pool_size + 1 and model.geom("terrain_floor").type == mujoco.mjtGeom.mjGEOM_PLANE
    pos = np.stack([model.geom(n).pos for n in names])
    np.testing.assert_allclose(pos, grid.tile_geoms([3], [2])["pos"][0])


def test_add_to_spec_refuses_inertia_from_geoms(grid):
    spec = mujoco.MjSpec()
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    with pytest.raises(ValueError, match="inertiafromgeom"):
        grid.add_to_spec(spec)


def test_tile_fields_equal_a_model_compiled_at_that_tile(grid):
    for row, col in [(0, 0), (9, 2), (5, 6), (9, 7)]:
        model = compile_tile(grid, row, col)
        geom_ids, bvh_rows = grid.pool_ids(model)
        fields = grid.tile_model_fields([row], [col])
        for name in TILE_FIELDS:
            compiled = getattr(model, name)
            compiled = compiled[bvh_rows] if name == "bvh_aabb" else compiled[geom_ids]
            np.testing.assert_allclose(fields[name][0], compiled, atol=1e-12, err_msg=name)


def test_write_tile_fields_moves_each_simulation_to_its_tile(grid):
    model = _spec_with_ball(grid, 0, 0).compile()
    sims = mjb.Batch(model, nsim=4, nthread=1)
    targets = [(9, 2), (4, 6), (7, 1)]
    grid.write_tile_fields(sims, np.array([1, 2, 3]), torch.tensor([t[0] for t in targets]),
                           torch.tensor([t[1] for t in targets]))
    reference = {0: compile_tile(grid, 0, 0)}
    for sim, (row, col) in zip([1, 2, 3], targets):
        reference[sim] = compile_tile(grid, row, col)
    for sim, ref in reference.items():
        moved = sims.get_model(sim)
        geom_ids, bvh_rows = grid.pool_ids(model)
        ref_geoms, ref_bvh = grid.pool_ids(ref)
        for name in TILE_FIELDS:
            rows_here, rows_ref = (bvh_rows, ref_bvh) if name == "bvh_aabb" else (geom_ids, ref_geoms)
            np.testing.assert_allclose(getattr(moved, name)[rows_here], getattr(ref, name)[rows_ref],
                                       atol=1e-12, err_msg=f"sim {sim} {name}")


def test_ball_rests_on_a_box_moved_in_by_write_tile_fields(grid):
    box_col = grid.col_types.index("box")
    flat_col = grid.col_types.index("flat")
    model = _spec_with_ball(grid, 0, flat_col).compile()
    sims = mjb.Batch(model, nsim=2, nthread=1)
    grid.write_tile_fields(sims, [1], [9], [box_col])
    box_x0, box_x1, box_y0, box_y1 = grid.layouts[9][box_col].params["extents"][2]
    top = grid.layouts[9][box_col].params["height"]
    xy = np.array([9 * grid.cfg.tile_length + (box_x0 + box_x1) / 2, box_col * grid.cfg.tile_width + (box_y0 + box_y1) / 2])
    sims.reset()
    qpos = sims.bind("qpos")
    qpos[:, :3] = [*xy, top + 0.4]
    qpos[:, 3:7] = [1, 0, 0, 0]
    sims.forward()
    sims.step(nstep=750)  # 1.5 s
    z = sims.bind("qpos")[:, 2]
    # sim 1 carries the box; sim 0 only its flat tile far away, so its ball drops to the safety floor
    assert z[1] == pytest.approx(top + BALL_RADIUS, abs=5e-3)
    assert z[0] < grid.cfg.safety_floor_z + BALL_RADIUS + 0.01
    assert np.abs(sims.bind("qvel")[1]).max() < 1e-2


def test_batch_ray_casts_see_the_moved_tile(grid):
    pads_col = grid.col_types.index("pads")
    model = compile_tile(grid, 0, 0)
    sims = mjb.Batch(model, nsim=2, nthread=1)
    grid.write_tile_fields(sims, [1], [9], [pads_col])
    rng = np.random.default_rng(0)
    hs = grid.horizontal_scale
    xy = np.stack([9 * grid.cfg.tile_length + rng.uniform(0, grid.cfg.tile_length, 400),
                   pads_col * grid.cfg.tile_width + rng.uniform(0, grid.cfg.tile_width, 400)], -1)
    centres = (np.floor(xy / hs) + 0.5) * hs
    pnt = np.concatenate([centres, np.full((len(xy), 1), 5.0)], -1)
    dist, _ = sims.ray(pnt, np.array([0.0, 0.0, -1.0]), ids=[1])
    heights = grid.height_at(torch.tensor(centres)).numpy()
    np.testing.assert_allclose(5.0 - dist[0], heights, atol=1e-3)
    assert (heights < -0.1).any() and (heights > 0.05).any()  # pit and raised pad sides were both hit


def test_pool_ids_rejects_a_model_without_the_pool(grid):
    with pytest.raises(ValueError, match="add_to_spec"):
        grid.pool_ids(mujoco.MjModel.from_xml_string("<mujoco/>"))


def test_write_tile_fields_checks_arguments(grid):
    spec = mujoco.MjSpec()
    grid.add_to_spec(spec)
    sims = mjb.Batch(spec.compile(), nsim=2, nthread=1)
    with pytest.raises(ValueError, match="rows"):
        grid.write_tile_fields(sims, [0], [10], [0])
    with pytest.raises(ValueError, match="sim_ids"):
        grid.write_tile_fields(sims, [0, 1], [1], [0])


def test_small_grid_pool_is_per_grid():
    flat_only = TerrainGrid(TerrainConfig(num_rows=2, num_cols=2, types=("flat",), weights=(1,)))
    assert flat_only.pool_size == 1


def test_tile_fields_from_chunked_catalogues(monkeypatch):
    import parkour_torchrl.terrain.grid as grid_module

    monkeypatch.setattr(grid_module, "_CATALOGUE_BODIES", 20)  # two tiles per catalogue model
    grid = TerrainGrid(TerrainConfig(num_rows=3, num_cols=6), seed=3)
    for row, col in [(0, 0), (1, 3), (2, 4), (2, 5)]:
        model = compile_tile(grid, row, col)
        geom_ids, bvh_rows = grid.pool_ids(model)
        fields = grid.tile_model_fields([row], [col])
        for name in TILE_FIELDS:
            compiled = getattr(model, name)[bvh_rows if name == "bvh_aabb" else geom_ids]
            np.testing.assert_allclose(fields[name][0], compiled, atol=1e-12, err_msg=f"{row, col} {name}")
