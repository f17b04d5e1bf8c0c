"""The height map tells the truth: MuJoCo's own ray casts into each simulation against height_at.

Scandots, the edge mask and the spawn heights all read :meth:`TerrainGrid.height_at`;
what a robot stands on is the geometry its simulation holds. Vertical rays
(``mujoco.mj_ray``) cast into each simulation's model, moved to its tile the way
``TerrainGrid.write_tile_fields`` and ``ParkourEnv`` move it, must hit what the map
reads: at random points of the tile and of the band around it out to the scandots'
reach, and near every edge of the tile's boxes. Within ``EDGE_BAND`` (2.6 cm) of an
edge the bilinear look-up blends the two sides (half a 5 cm cell); everywhere else the
error must stay under 1 mm.

Rough tiles are height fields (one per tile, its ring included). There MuJoCo collides
with two triangles per cell between the cell centres, so an obstacle's wall is a slope
one cell wide: from half a cell before the box's edge to half a cell past it, the same
2.6 cm band (a tilted pad's raised edge, whose side leans out up to 2.2 cm past the cell
boundary, ends on either side of a cell centre: its slope lies between that centre and
the next). ``height_at`` interpolates on the same triangles, so on height fields no band
is excluded: the error must stay under 1 mm at every point, walls included. Against the
smooth boxes of the same seed: away from the band the rough ground lies within the
roughness height of their surface (the obstacles are where they were); inside it, between
their heights at the four cell centres around the point (the wall's slope spans one cell).
"""

import math

import mujoco
import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import map_errors, ray_heights, simulation_models

from parkour_torchrl.layout import SCANDOTS_X, SCANDOTS_Y
from parkour_torchrl.terrain import TerrainConfig, TerrainGrid

# a scandot lies at most this far from the base, whatever the robot's heading
REACH = math.hypot(max(map(abs, SCANDOTS_X)), max(map(abs, SCANDOTS_Y)))
TOLERANCE = 1e-3


def _probe_points(grid: TerrainGrid, row: int, col: int, n_random: int, n_edge: int,
                  rng: np.random.Generator) -> np.ndarray:
    """World xy: uniform over tile (row, col) grown by REACH, and around each of its boxes' edges."""
    cfg = grid.cfg
    origin = np.array([row * cfg.tile_length, col * cfg.tile_width])
    size = np.array([cfg.tile_length, cfg.tile_width])
    pts = [origin - REACH + rng.uniform(0, 1, (n_random, 2)) * (size + 2 * REACH)]
    lo, hi = grid.layouts[row][col].box_bounds()
    for box_lo, box_hi in zip(lo, hi):
        for axis in (0, 1):
            along = rng.uniform(box_lo[1 - axis], box_hi[1 - axis], n_edge)
            across = np.where(rng.uniform(size=n_edge) < 0.5, box_lo[axis], box_hi[axis])
            across = across + rng.uniform(-0.12, 0.12, n_edge)
            pts.append(np.stack([across, along] if axis == 0 else [along, across], -1) + origin)
    return np.concatenate(pts)


def _worst(grid: TerrainGrid, tiles, n_random: int, n_edge: int, seed: int) -> tuple[float, float, tuple]:
    """Largest map error away from edges over ``tiles``, the share of points checked, the worst tile."""
    rng = np.random.default_rng(seed)
    worst, worst_tile, checked, total = 0.0, None, 0, 0
    for (row, col), model in zip(tiles, simulation_models(grid, tiles)):
        errors, away = map_errors(grid, model, _probe_points(grid, row, col, n_random, n_edge, rng))
        if away.any() and errors[away].max() > worst:
            worst, worst_tile = float(errors[away].max()), (row, col)
        checked += int(away.sum())
        total += len(away)
    return worst, checked / total, worst_tile


def _every_tile(grid: TerrainGrid) -> list[tuple[int, int]]:
    return [(r, c) for r in range(grid.num_rows) for c in range(grid.num_cols)]


def _every_type_and_row(grid: TerrainGrid) -> list[tuple[int, int]]:
    first_col = {t: grid.col_types.index(t) for t in dict.fromkeys(grid.col_types)}
    return [(r, c) for r in range(grid.num_rows) for c in first_col.values()]


def test_ring_reaches_as_far_as_the_scandots():
    assert TerrainConfig().ring_width >= REACH


def test_height_map_matches_ray_casts_on_every_type_and_difficulty(grid):
    """Every type at every difficulty of the default grid, the grid's sides included."""
    tiles = _every_type_and_row(grid)
    assert len(tiles) == 60
    worst, checked, tile = _worst(grid, tiles, n_random=150, n_edge=8, seed=0)
    assert checked > 0.75  # most points lie away from edges: the comparison covers the terrain
    assert worst < TOLERANCE, f"tile {tile}: height_at is {worst:.4f} m off the ray cast"


def _each_env_simulation(env):
    """Per simulation of ``env``: (sim, row, col, its model, |height_at - ray|, away from edges) at 104 probe points."""
    grid, rng = env.terrain, np.random.default_rng(1)
    for sim, (row, col) in enumerate(zip(env.terrain_levels.tolist(), env.terrain_cols.tolist())):
        model = env.sim.env_model(sim)
        data = mujoco.MjData(model)
        data.qpos[2] = -100.0  # the robot out of the rays' way
        errors, away = map_errors(grid, model, _probe_points(grid, row, col, 100, 4, rng), data=data)
        yield sim, row, col, model, errors, away


def test_env_simulations_hold_what_their_scandots_read():
    """The same through ParkourEnv's own tile writes, on the tiles its resets chose."""
    from parkour_torchrl.envs import ParkourEnv

    env = ParkourEnv(num_envs=12, terrain={"num_rows": 3, "num_cols": 6}, curriculum={"max_init_level": 2},
                     num_threads=1, seed=0)
    env.reset()
    grid = env.terrain
    tiles = set()
    for sim, row, col, _, errors, away in _each_env_simulation(env):
        assert away.mean() > 0.7
        assert errors[away].max() < TOLERANCE, (sim, row, col, errors[away].max())
        tiles.add((row, col))
    assert len(tiles) >= 6


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_height_map_matches_ray_casts_on_every_tile_of_the_paper_grid(seed):
    """EP's 10 x 40 grid of the paper's types, every tile, densely."""
    cfg = TerrainConfig.paper(types=("pads", "hurdle", "flat", "step", "gap"), weights=(0.2,) * 5)
    grid = TerrainGrid(cfg, seed=seed)
    worst, checked, tile = _worst(grid, _every_tile(grid), n_random=400, n_edge=20, seed=seed)
    assert checked > 0.75
    assert worst < TOLERANCE, f"tile {tile}: height_at is {worst:.4f} m off the ray cast"


ROUGH = (0.02, 0.06)  # EP: terrain.height, u[0.02, 0.06] m per tile


def _roughness_height_near(grid: TerrainGrid, xy: np.ndarray) -> np.ndarray:
    """The largest roughness height of the tiles within a cell of each point (probes reach into
    the neighbours, and the triangles across a tile boundary blend both tiles' noise)."""
    hs = grid.horizontal_scale
    heights = []
    for dx, dy in ((-hs, -hs), (-hs, hs), (hs, -hs), (hs, hs)):
        rows, cols = grid.tile_of(torch.tensor(xy + [dx, dy]))
        heights.append(grid.roughness_heights[rows, cols].double().numpy())
    return np.max(heights, 0)


def _rough_and_smooth_errors(rough: TerrainGrid, smooth: TerrainGrid, tiles, n_random: int, n_edge: int,
                             seed: int) -> dict:
    """Over ``tiles``: the worst |height_at - ray| of the rough grid at every probe point, and the
    worst excess of the rough surface over the roughness height from the smooth boxes' surface,
    away from and within the 2.6 cm band of the boxes' edges."""
    rng = np.random.default_rng(seed)
    out = {"map": (0.0, None), "away": (0.0, None), "band": (0.0, None), "checked_away": 0, "total": 0}
    # a few tiles at a time: each simulation's own model is a copy with every tile's height
    # field (113 MB on the paper grid), which mujoco.batch itself shares
    chunks = [tiles[k:k + 8] for k in range(0, len(tiles), 8)]
    pairs = ((tile, rough_model, smooth_model) for chunk in chunks
             for tile, rough_model, smooth_model in zip(chunk, simulation_models(rough, chunk),
                                                        simulation_models(smooth, chunk)))
    for (row, col), rough_model, smooth_model in pairs:
        pts = _probe_points(smooth, row, col, n_random, n_edge, rng)
        hit, _ = ray_heights(rough_model, pts)
        looked_up = rough.height_at(torch.tensor(pts)).double().numpy()
        worst = float(np.abs(looked_up - hit).max())
        if worst > out["map"][0]:
            out["map"] = (worst, (row, col))
        h = _roughness_height_near(rough, pts)
        _, away = map_errors(smooth, smooth_model, pts)
        smooth_hit, _ = ray_heights(smooth_model, pts)
        beyond = (np.abs(hit - smooth_hit) - h)[away]
        if beyond.size and beyond.max() > out["away"][0]:
            out["away"] = (float(beyond.max()), (row, col))
        # the four cell centres around each point: the height field's vertices there
        hs = rough.horizontal_scale
        base = (np.floor(pts[~away] / hs - 0.5) + 0.5) * hs
        corners = np.stack([base + np.array(o) * hs for o in ((0, 0), (1, 0), (0, 1), (1, 1))], 1)
        around, _ = ray_heights(smooth_model, corners.reshape(-1, 2))
        around = around.reshape(-1, 4)
        low, high = around.min(1) - h[~away], around.max(1) + h[~away]
        outside = np.maximum(low - hit[~away], hit[~away] - high)
        if outside.size and outside.max() > out["band"][0]:
            out["band"] = (float(outside.max()), (row, col))
        out["checked_away"] += int(away.sum())
        out["total"] += len(pts)
    return out


def test_rough_height_map_matches_ray_casts_on_every_type_and_difficulty(grid):
    """EP's roughness on the default grid, every type and difficulty, through write_tile_fields."""
    rough = TerrainGrid(grid.cfg.replace(roughness=ROUGH), seed=0)
    assert rough.uses_hfield and rough.pool_size == 1
    tiles = _every_type_and_row(rough)
    out = _rough_and_smooth_errors(rough, grid, tiles, n_random=150, n_edge=8, seed=0)
    assert out["map"][0] < TOLERANCE, f"tile {out['map'][1]}: height_at is {out['map'][0]:.5f} m off the ray cast"
    assert out["checked_away"] > 0.75 * out["total"]
    assert out["away"][0] < TOLERANCE, f"tile {out['away'][1]}: {out['away'][0]:.4f} m beyond the roughness"
    assert out["band"][0] < TOLERANCE, f"tile {out['band'][1]}: a wall slope {out['band'][0]:.4f} m outside its sides"


def test_rough_env_simulations_hold_what_their_scandots_read():
    """ParkourEnv's own tile writes (geom_dataid included) on rough tiles."""
    from parkour_torchrl.envs import ParkourEnv

    env = ParkourEnv(num_envs=12, terrain={"num_rows": 3, "num_cols": 6, "roughness": list(ROUGH)},
                     curriculum={"max_init_level": 2}, num_threads=1, seed=0)
    env.reset()
    grid = env.terrain
    assert grid.uses_hfield
    tiles = set()
    for sim, row, col, model, errors, _ in _each_env_simulation(env):
        assert model.geom_dataid[grid.pool_ids(model)[0][0]] == row * grid.num_cols + col
        assert errors.max() < TOLERANCE, (sim, row, col, errors.max())  # every point: no band on height fields
        tiles.add((row, col))
    assert len(tiles) >= 6


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_rough_height_map_matches_ray_casts_on_every_tile_of_the_paper_grid(seed):
    """conf/env/paper.yaml's terrain: EP's 10 x 40 grid of the paper's types, roughened, every tile."""
    cfg = TerrainConfig.paper(types=("pads", "hurdle", "flat", "step", "gap"), weights=(0.2,) * 5)
    rough, smooth = TerrainGrid(cfg.replace(roughness=ROUGH), seed=seed), TerrainGrid(cfg, seed=seed)
    out = _rough_and_smooth_errors(rough, smooth, _every_tile(rough), n_random=200, n_edge=10, seed=seed)
    assert out["map"][0] < TOLERANCE, out
    assert out["away"][0] < TOLERANCE and out["band"][0] < TOLERANCE, out
