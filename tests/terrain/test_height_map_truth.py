"""The height map tells the truth: MuJoCo's own ray casts into each simulation against height_at.

Scandots, the edge mask and the spawn heights all read :meth:`TerrainGrid.height_at`;
what a robot stands on is the geometry its simulation holds. Vertical rays
(``mujoco.mj_ray``) cast into each simulation's model, moved to its tile the way
``TerrainGrid.write_tile_fields`` and ``ParkourEnv`` move it, must hit what the map
reads: at random points of the tile and of the band around it out to the scandots'
reach, and near every edge of the tile's boxes. Within ``EDGE_BAND`` (2.6 cm) of an
edge the bilinear look-up blends the two sides (half a 5 cm cell); everywhere else the
error must stay under 1 mm.
"""

import math

import mujoco
import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import map_errors, simulation_models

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


def test_env_simulations_hold_what_their_scandots_read():
    """The same through ParkourEnv's own tile writes, on the tiles its resets chose."""
    from parkour_torchrl.envs import ParkourEnv

    env = ParkourEnv(num_envs=12, terrain={"num_rows": 3, "num_cols": 6}, curriculum={"max_init_level": 2},
                     num_threads=1, seed=0)
    env.reset()
    grid = env.terrain
    rng = np.random.default_rng(1)
    tiles = set()
    for sim, (row, col) in enumerate(zip(env.terrain_levels.tolist(), env.terrain_cols.tolist())):
        model = env.sim.native.get_model(sim)
        data = mujoco.MjData(model)
        data.qpos[2] = -100.0  # the robot out of the rays' way
        errors, away = map_errors(grid, model, _probe_points(grid, row, col, 100, 4, rng), data=data)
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
