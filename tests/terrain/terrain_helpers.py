"""Helpers of the terrain tests: compile one tile, move simulations, cast vertical rays at them."""

import mujoco
import numpy as np
import torch

from parkour_torchrl.sim.backends.mujoco_batch import MujocoBatchBackend
from parkour_torchrl.terrain import TerrainGrid
from parkour_torchrl.terrain import TILE_FIELDS

# Bilinear look-ups between 5 cm cell centres blend the two sides of an edge within half
# a cell of it: 2.5 cm, and a little for float32 cell coordinates 180 m from the origin.
EDGE_BAND = 0.026


def compile_tile(grid: TerrainGrid, row: int, col: int) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    grid.add_to_spec(spec, row, col)
    return spec.compile()


def ray_heights(model: mujoco.MjModel, xy: np.ndarray, z_top: float = 5.0, with_normals: bool = False,
                data: mujoco.MjData | None = None):
    """Height hit by a vertical ray cast down from z_top at each xy, the geom it hit (and the normal).

    ``data``: the state to cast in (a fresh one at the model's reference pose if None).
    """
    data = mujoco.MjData(model) if data is None else data
    mujoco.mj_forward(model, data)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    heights, geoms = np.empty(len(xy)), np.empty(len(xy), np.int64)
    normals = np.zeros((len(xy), 3))
    geomid = np.zeros(1, np.int32)
    normal = np.zeros(3)
    down = np.array([0.0, 0.0, -1.0])
    for k, (x, y) in enumerate(xy):
        dist = mujoco.mj_ray(model, data, np.array([x, y, z_top]), down, None, 1, -1, geomid, normal)
        heights[k] = z_top - dist if dist >= 0 else -np.inf
        geoms[k] = geomid[0]
        normals[k] = normal
    return (heights, geoms, normals) if with_normals else (heights, geoms)


def simulation_models(grid: TerrainGrid, tiles) -> list[mujoco.MjModel]:
    """One simulation per (row, col) of ``tiles``, moved there as ParkourEnv moves them.

    One model compiled at tile (0, 0), a ``mujoco.batch`` of ``len(tiles)`` simulations,
    :meth:`TerrainGrid.write_tile_fields`, then each simulation's own model.
    """
    spec = mujoco.MjSpec()
    grid.add_to_spec(spec)
    backend = MujocoBatchBackend(spec.compile(), len(tiles), per_env_fields=TILE_FIELDS, num_threads=1)
    sims = backend._batch  # the mujoco.batch.Batch underneath, for its ray casts and bind
    grid.write_tile_fields(backend, np.arange(len(tiles)), [t[0] for t in tiles], [t[1] for t in tiles])
    return [sims.get_model(i) for i in range(len(tiles))]


def map_errors(grid: TerrainGrid, model: mujoco.MjModel, xy: np.ndarray, band: float = EDGE_BAND,
               data: mujoco.MjData | None = None):
    """|height_at - ray height| at ``xy``, and whether each point is ``band`` away from every edge.

    A point is away from edges when rays at the 8 points ``band`` from it in x, y and
    diagonally hit the plane that the ray at the point hit (same height along its
    normal): no jump or crease lies within ``band`` of it.
    """
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    offsets = np.array([(dx, dy) for dx in (-band, 0.0, band) for dy in (-band, 0.0, band)])
    heights, _, normals = ray_heights(model, (xy[:, None] + offsets[None]).reshape(-1, 2), with_normals=True,
                                      data=data)
    heights, normals = heights.reshape(len(xy), 9), normals.reshape(len(xy), 9, 3)
    h0, n0 = heights[:, 4:5], normals[:, 4]
    with np.errstate(invalid="ignore"):
        plane = h0 - (n0[:, None, 0] * offsets[None, :, 0] + n0[:, None, 1] * offsets[None, :, 1]) / n0[:, None, 2]
        away = np.isfinite(h0[:, 0]) & (np.abs(heights - plane) < 1e-6).all(1)
    looked_up = grid.height_at(torch.tensor(xy)).double().numpy()
    return np.abs(looked_up - heights[:, 4]), away
