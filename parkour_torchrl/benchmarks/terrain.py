"""What a simulation's terrain costs: pool of boxes vs whole grid vs height fields, smooth and rough.

Steps ``--nsim`` Go2 simulations (``mujoco.batch``) standing in the default pose
on one tile of the default grid, the terrain built in four ways, and prints
simulation substeps per second and CPU time per substep (medians of
``--repeats`` interleaved runs) and the cost of
132 scandot ray casts per simulation against the same geometry, next to the
torch height-map look-up that replaces them::

    python -m parkour_torchrl.benchmarks.terrain [--nsim 64] [--nthread 2]

Then the time to build EP's whole roughened grid (10 x 40 tiles, 400 height fields of
440 x 160 vertices) into one MuJoCo model, as ``env=paper`` does at start-up.

Terrains: ``pool`` (the tile's P boxes, what the env uses when smooth: its own and
its ring of neighbours), ``pool, no ring`` (its own boxes only, ``ring_width=0``),
``grid`` (every box of the grid in every simulation), ``hfield`` (the tile and its
ring as one MuJoCo height field at the height-map resolution, smooth:
``geometry="hfield"``), ``hfield+rough`` (the same with EP's roughness, u[0.02, 0.06] m
per tile, what the env uses when rough; the tile's drawn height is printed) and
``hfield+rough 0.06`` (every tile at EP's largest height, the worst case).
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np
import torch
from mujoco import batch as mjb

from parkour_torchrl.layout import SCANDOTS_X, SCANDOTS_Y
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import go2_spec
from parkour_torchrl.terrain.config import TerrainConfig
from parkour_torchrl.terrain.grid import TerrainGrid


def _robot_spec() -> mujoco.MjSpec:
    return go2_spec()


def _pool_model(grid: TerrainGrid, row: int, col: int) -> mujoco.MjModel:
    spec = _robot_spec()
    grid.add_to_spec(spec, row, col)
    return spec.compile()


def _whole_grid_model(grid: TerrainGrid) -> mujoco.MjModel:
    spec = _robot_spec()
    for r in range(grid.num_rows):
        for c in range(grid.num_cols):
            geoms = grid.tile_geoms([r], [c])
            n = grid.layouts[r][c].num_boxes  # the tile's own boxes; the rest of its pool is its ring
            for pos, size, quat in zip(geoms["pos"][0, :n], geoms["size"][0, :n], geoms["quat"][0, :n]):
                spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size, quat=quat)
    return spec.compile()


def _stand(batch: mjb.Batch, origin: np.ndarray) -> None:
    batch.reset()
    qpos = batch.bind("qpos")
    qpos[:, :3] = origin + np.array([0.0, 0.0, go2.SPAWN_HEIGHT])
    qpos[:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    qpos[:, 7:19] = go2.DEFAULT_JOINT_POS_VEC
    batch.bind("ctrl")[:] = go2.DEFAULT_JOINT_POS_VEC
    batch.forward()


def _timed(fn) -> tuple[float, float]:
    """(wall seconds, CPU seconds of all threads) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nsim", type=int, default=64)
    parser.add_argument("--nthread", type=int, default=2)
    parser.add_argument("--substeps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--type", default="gap", help="terrain type of the tile stood on")
    args = parser.parse_args()

    grid = TerrainGrid(TerrainConfig(), seed=0)
    no_ring = TerrainGrid(TerrainConfig(ring_width=0.0), seed=0)
    smooth_field = TerrainGrid(TerrainConfig(geometry="hfield"), seed=0)
    rough = TerrainGrid(TerrainConfig(roughness=(0.02, 0.06)), seed=0)
    roughest = TerrainGrid(TerrainConfig(roughness=0.06), seed=0)
    row, col = grid.num_rows - 1, grid.col_types.index(args.type)

    def standing(g: TerrainGrid) -> np.ndarray:
        # on the first piece past the start platform, where there is terrain around the feet
        return g.goals[row, col, 1].double().numpy()

    origin = standing(grid)
    models = {
        f"pool (P={grid.pool_size})": (_pool_model(grid, row, col), origin),
        f"pool, no ring (P={no_ring.pool_size})": (_pool_model(no_ring, row, col), origin),
        f"grid ({sum(t.num_boxes for row in grid.layouts for t in row)} boxes)": (_whole_grid_model(grid), origin),
        "hfield": (_pool_model(smooth_field, row, col), standing(smooth_field)),
        f"hfield+rough {float(rough.roughness_heights[row, col]):.3f}": (_pool_model(rough, row, col),
                                                                       standing(rough)),
        "hfield+rough 0.06": (_pool_model(roughest, row, col), standing(roughest)),
    }
    scan = np.array([(x, y) for x in SCANDOTS_X for y in SCANDOTS_Y])
    batches = {}
    for name, (model, start) in models.items():
        batch = mjb.Batch(model, nsim=args.nsim, nthread=args.nthread)
        _stand(batch, start)
        batch.step(nstep=50)  # settle into contact
        base = batch.bind("xpos")[:, 1]
        pnt = np.concatenate([base[:, None, :2] + scan[None], np.full((args.nsim, len(scan), 1), 3.0)], -1)
        batches[name] = (batch, pnt)
    # interleaved repeats, so that load from other processes hits every terrain alike
    step_wall, step_cpu, ray_wall = ({name: [] for name in batches} for _ in range(3))
    for _ in range(args.repeats):
        for name, (batch, pnt) in batches.items():
            wall, cpu = _timed(lambda: batch.step(nstep=args.substeps))
            step_wall[name].append(wall)
            step_cpu[name].append(cpu)
            ray_wall[name].append(_timed(lambda: batch.ray(pnt, np.array([0.0, 0.0, -1.0])))[0])
    med = statistics.median
    print(f"{args.nsim} simulations, {args.nthread} threads, {args.substeps} substeps, tile ({row}, {col})"
          f" {args.type}; medians of {args.repeats} interleaved runs")
    print(f"{'terrain':<26}{'substeps/s':>12}{'env steps/s':>13}{'CPU us/substep':>16}{'ray scan ms':>13}{'ngeom':>7}")
    for name, (batch, _) in batches.items():
        n = args.nsim * args.substeps
        rate = n / med(step_wall[name])
        print(f"{name:<26}{rate:>12.0f}{rate / go2.DECIMATION:>13.0f}{med(step_cpu[name]) / n * 1e6:>16.1f}"
              f"{med(ray_wall[name]) * 1e3:>13.2f}{batch.model.ngeom:>7}")
    pts = torch.as_tensor(np.broadcast_to(scan, (args.nsim, len(scan), 2)) + origin[:2], dtype=torch.float32)
    lookup = med([_timed(lambda: grid.height_at(pts))[0] for _ in range(20)])
    print(f"torch height_at for the same {args.nsim} x {len(scan)} scandots: {lookup * 1e3:.2f} ms")
    wall, cpu = _timed(_paper_grid_model)
    print(f"EP's roughened 10 x 40 grid as one model (400 height fields): {wall:.1f} s wall, {cpu:.1f} s CPU")


def _paper_grid_model() -> mujoco.MjModel:
    cfg = TerrainConfig.paper(types=("pads", "hurdle", "flat", "step", "gap"), weights=(0.2,) * 5,
                              roughness=(0.02, 0.06))
    spec = mujoco.MjSpec()
    TerrainGrid(cfg, seed=0).add_to_spec(spec)
    return spec.compile()


if __name__ == "__main__":
    main()
