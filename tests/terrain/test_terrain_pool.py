"""One tile per simulation: the fixed geom pool and the per-simulation tile move."""

import math

import mujoco
import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import compile_tile, map_errors, simulation_models

from parkour_torchrl.layout import SCANDOTS_X, SCANDOTS_Y
from parkour_torchrl.sim.backends.mujoco_batch import MujocoBatchBackend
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


def _expanded(grid, rows, cols, margin):
    """(n, 2) low and high xy corners of tiles (rows, cols) grown by ``margin``."""
    lo = np.stack([rows * grid.cfg.tile_length, cols * grid.cfg.tile_width], -1) - margin
    return lo, lo + np.array([grid.cfg.tile_length, grid.cfg.tile_width]) + 2 * margin


def test_every_tile_emits_the_same_pool_its_boxes_then_its_ring(grid):
    P = grid.pool_size
    rows, cols = np.meshgrid(np.arange(grid.num_rows), np.arange(grid.num_cols), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    geoms = grid.tile_geoms(rows, cols)
    assert geoms["pos"].shape == geoms["size"].shape == (grid.num_rows * grid.num_cols, P, 3)
    assert geoms["quat"].shape == (grid.num_rows * grid.num_cols, P, 4)
    assert (geoms["size"] > 0).all()
    np.testing.assert_allclose(np.linalg.norm(geoms["quat"], axis=-1), 1.0)
    # unused slots are parked below the safety floor, out of reach
    tops = geoms["pos"][..., 2] + geoms["size"][..., 2]
    parked = tops < grid.cfg.safety_floor_z
    assert parked.any() and (geoms["pos"][parked][:, 2] < grid.cfg.safety_floor_z - 10).all()
    # the first slots hold the tile's own boxes, as its layout places them
    for k, (r, c) in enumerate(zip(rows, cols)):
        tile = grid.layouts[r][c]
        shift = [r * grid.cfg.tile_length, c * grid.cfg.tile_width, 0.0]
        np.testing.assert_allclose(geoms["pos"][k, :tile.num_boxes], tile.centers + shift)
        np.testing.assert_allclose(geoms["size"][k, :tile.num_boxes], tile.half_sizes)
    # every used slot comes within ring_width of its tile: the tile's neighbours, never further
    lo, hi = _expanded(grid, rows, cols, grid.cfg.ring_width)
    box_lo = geoms["pos"][..., :2] - geoms["size"][..., :2]
    box_hi = geoms["pos"][..., :2] + geoms["size"][..., :2]
    near = (box_lo < hi[:, None]).all(-1) & (box_hi > lo[:, None]).all(-1)
    assert near[~parked].all()
    # with the ring, a pool is several times a tile's 9 boxes (gaps and pads: pit floor,
    # start, 6 pieces, final platform); without it, just those
    assert 9 < P <= 50
    assert TerrainGrid(grid.cfg.replace(ring_width=0.0), seed=0).pool_size == 9


def _off_tile_points(grid, row, col, n, reach, rng):
    """``n`` random points off tile (row, col) that lie within ``reach`` of it."""
    lo, hi = _expanded(grid, np.array([row]), np.array([col]), reach)
    tile_lo, tile_hi = _expanded(grid, np.array([row]), np.array([col]), 0.0)
    out = np.empty((0, 2))
    while len(out) < n:
        pts = rng.uniform(lo[0], hi[0], (4 * n, 2))
        off = ~((pts > tile_lo[0]) & (pts < tile_hi[0])).all(-1)
        out = np.concatenate([out, pts[off]])
    return out[:n]


def test_simulations_hold_the_ground_the_map_shows_around_their_tile(grid):
    """Off its tile, out to where a scandot can land, a simulation holds what height_at reads.

    Tiles of every type at both ends of the grid, and both sides of it: neighbours'
    ground, pits and obstacles, and past the grid EP's flat border.
    """
    reach = math.hypot(max(map(abs, SCANDOTS_X)), max(map(abs, SCANDOTS_Y)))
    assert grid.cfg.ring_width >= reach
    first_col = {t: grid.col_types.index(t) for t in dict.fromkeys(grid.col_types)}
    tiles = [(r, c) for r in (0, grid.num_rows - 1) for c in first_col.values()]
    tiles += [(0, grid.num_cols - 1), (4, grid.num_cols - 1), (grid.num_rows - 1, grid.num_cols - 1)]
    rng = np.random.default_rng(0)
    for (row, col), model in zip(tiles, simulation_models(grid, tiles)):
        errors, away = map_errors(grid, model, _off_tile_points(grid, row, col, 250, reach, rng))
        assert away.mean() > 0.8, (row, col)
        assert errors[away].max() < 1e-3, (row, col, errors[away].max(), (errors[away] >= 1e-3).sum())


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
    backend = MujocoBatchBackend(model, 4, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    targets = [(9, 2), (4, 6), (7, 1)]
    grid.write_tile_fields(backend, np.array([1, 2, 3]), torch.tensor([t[0] for t in targets]),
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
    backend = MujocoBatchBackend(model, 2, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    grid.write_tile_fields(backend, [1], [9], [box_col])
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
    backend = MujocoBatchBackend(model, 2, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    grid.write_tile_fields(backend, [1], [9], [pads_col])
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
    backend = MujocoBatchBackend(spec.compile(), 2, per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    with pytest.raises(ValueError, match="rows"):
        grid.write_tile_fields(backend, [0], [10], [0])
    with pytest.raises(ValueError, match="sim_ids"):
        grid.write_tile_fields(backend, [0, 1], [1], [0])


def test_small_grid_pool_is_per_grid():
    cfg = TerrainConfig(num_rows=2, num_cols=2, types=("flat",), weights=(1,))
    # its own slab, the three others within the ring, the border on two sides
    assert TerrainGrid(cfg).pool_size == 6
    assert TerrainGrid(cfg.replace(ring_width=0.0)).pool_size == 1


def test_tile_fields_from_chunked_catalogues(monkeypatch):
    import parkour_torchrl.terrain.pool as pool_module

    monkeypatch.setattr(pool_module, "_CATALOGUE_BODIES", 20)  # two tiles per catalogue model
    grid = TerrainGrid(TerrainConfig(num_rows=3, num_cols=6), seed=3)
    for row, col in [(0, 0), (1, 3), (2, 4), (2, 5)]:
        model = compile_tile(grid, row, col)
        geom_ids, bvh_rows = grid.pool_ids(model)
        fields = grid.tile_model_fields([row], [col])
        for name in TILE_FIELDS:
            compiled = getattr(model, name)[bvh_rows if name == "bvh_aabb" else geom_ids]
            np.testing.assert_allclose(fields[name][0], compiled, atol=1e-12, err_msg=f"{row, col} {name}")
