"""Helpers of the terrain tests: compile one tile, cast vertical rays at it."""

import mujoco
import numpy as np

from parkour_torchrl.terrain import TerrainGrid


def compile_tile(grid: TerrainGrid, row: int, col: int) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    grid.add_to_spec(spec, row, col)
    return spec.compile()


def ray_heights(model: mujoco.MjModel, xy: np.ndarray, z_top: float = 5.0, with_normals: bool = False):
    """Height hit by a vertical ray cast down from z_top at each xy, the geom it hit (and the normal)."""
    data = mujoco.MjData(model)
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
