"""A terrain type of your own, defined entirely in this file, in a ParkourEnv.

``DescentTerrain`` ("descent") is stairs down: the robot starts on a plateau, whose
height grows with the tile's difficulty, and steps down three drops to the ground, a
course the built-in types (which all start at ground level) lack. It is one dataclass:
its parameters (``height``, ``tread``), its generator (``generate``, boxes laid out with
the tile builder in 5 cm cells) and its worst-case footprint (``footprint``, which lets
a grid too short for it be refused before anything is built). ``@register_terrain_type``
gives it its name, and from there on it is a type like any built-in one: a
``TerrainConfig`` lists it in ``types`` and takes its parameters in ``type_configs`` (as
a yaml ``terrain:`` block would spell them), and the grid builds its height map, edges,
goals and per-simulation geom pools, which the curriculum moves envs across.

The script builds a grid of it beside flat tiles, then two ParkourEnvs that differ only
in their terrain type, and shows what the new type changes: the robots stand on the
plateau (their base higher by its height), each simulation's own MuJoCo model holds it
(a ray cast down at the spawn point hits its top), and the scandots see its first drop.
Run::

    python examples/custom_terrain_type.py
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.terrain import (
    Footprint,
    Ramp,
    Range,
    TerrainConfig,
    TerrainGrid,
    TerrainType,
    TileBuilder,
    TileGeometry,
    TileLayout,
    lerp,
    ramp_param,
    range_param,
    register_terrain_type,
)

NUM_DROPS = 3
GROUND_GOAL_SPACING = 1.0  # m between the goals on the ground after the last drop


@register_terrain_type("descent")
@dataclass
class DescentTerrain(TerrainType):
    """Stairs down: a plateau ``height`` above the ground, then three drops of a third of it each.

    The plateau is the start platform, the whole tile wide; two terraces follow, each
    ``tread`` long, then the ground. Goals: the start, two on each terrace, two on the
    ground, the final one. ParkourEnv ends an episode whose base falls 0.25 m below its
    tile's spawn point, so a plateau much above 0.5 m would end every descent.

    Args:
        height: ramp, plateau height above the ground (m), by difficulty.
        tread: range, length of each terrace along x (m).
    """

    height: Ramp = ramp_param((0.15, 0.45))
    tread: Range = range_param((1.0, 1.6))

    def generate(self, tile: TileBuilder) -> TileLayout:
        top = lerp(self.height, tile.difficulty)
        bottom = -tile.geometry.ground_thickness
        tile.slab(0, tile.platform, 0, tile.ny, top, bottom)  # the plateau, where the robot spawns
        goals = [tile.start_goal()]
        levels = []
        x = tile.platform
        for drop in range(1, NUM_DROPS):
            length = tile.uniform_cells(self.tread)
            level = top * (NUM_DROPS - drop) / NUM_DROPS
            tile.slab(x, x + length, 0, tile.ny, level, bottom)
            goals += [(x + length / 3, tile.mid + tile.lateral()), (x + 2 * length / 3, tile.mid + tile.lateral())]
            levels.append(level)
            x += length
        tile.ground(x, tile.nx, 0, tile.ny, bottom)  # the last drop, to the ground at z = 0
        spacing = tile.cells(GROUND_GOAL_SPACING)
        goals += [(x + spacing, tile.mid + tile.lateral()), (x + 2 * spacing, tile.mid + tile.lateral()),
                  (x + 3 * spacing, tile.mid)]
        return tile.finish(goals, {"height": top, "levels": levels})

    def footprint(self, geometry: TileGeometry) -> Footprint:
        # the terraces span the tile's width; the goals stray from its centre line by the lateral offset
        length = geometry.platform_length + (NUM_DROPS - 1) * self.tread[1] + 3 * GROUND_GOAL_SPACING
        return Footprint(length=length, half_width=geometry.lateral_offset, length_param="tread")


# A dict of TerrainConfig fields, as ParkourEnv(terrain=...) and a yaml `terrain:` block take it.
# The 1.5 m start platform puts the first drop within the scandots' 1.2 m reach of the spawn point.
DESCENT_TERRAIN = {
    "num_rows": 2, "num_cols": 1, "types": ["descent"], "weights": [1.0], "platform_length": 1.5,
    "type_configs": {"descent": {"height": [0.2, 0.4]}}, "seed": 0,
}


def _env(terrain: dict) -> ParkourEnv:
    # no reset joint noise and no pushes: robots that stand still, so that what differs is the terrain
    return ParkourEnv(num_envs=4, terrain=terrain, curriculum={"max_init_level": 1}, reset_joint_noise=None,
                      random_initial_episode_length=False, randomization={"push_interval_s": None},
                      num_threads=1, torch_threads=1, seed=0)


def _ray_down(model: mujoco.MjModel, xy: torch.Tensor, z_top: float = 5.0) -> float:
    """Height a ray cast straight down at world ``xy`` hits in ``model`` (the robot excluded: group 0 only)."""
    data = mujoco.MjData(model)
    data.qpos[2] = -100.0  # the robot out of the ray's way
    mujoco.mj_forward(model, data)
    geomid = np.zeros(1, np.int32)
    point = np.array([float(xy[0]), float(xy[1]), z_top])
    return z_top - mujoco.mj_ray(model, data, point, np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)


def grid_summary() -> dict:
    """A 2 x 2 grid of descent and flat tiles: its columns and the plateau height of each descent tile."""
    grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=2, types=("descent", "flat"), weights=(1, 1)), seed=0)
    col = grid.col_types.index("descent")
    plateau = grid.height_at(grid.origins[:, col, :2])
    print(f"grid: columns {grid.col_types}, pool of {grid.pool_size} boxes per simulation;"
          f" plateau by row {[round(float(h), 3) for h in plateau]} m")
    return {"col_types": grid.col_types, "plateau": plateau, "heights": [grid.layouts[r][col].params["height"]
                                                                         for r in range(grid.num_rows)]}


def env_comparison(steps: int = 25) -> dict:
    """ParkourEnvs on descent and on flat tiles, zero actions for ``steps``: base heights, rays, scandots."""
    flat_terrain = {**DESCENT_TERRAIN, "types": ["flat"], "type_configs": {}}
    out = {}
    for name, terrain in (("descent", DESCENT_TERRAIN), ("flat", flat_terrain)):
        env = _env(terrain)
        td = env.reset()
        scandots = td["scandots"].clone()
        spawn = env.terrain.origins[env.terrain_levels, env.terrain_cols]
        rays = torch.tensor([_ray_down(env.sim.env_model(i), spawn[i, :2]) for i in range(env.num_envs)],
                            dtype=torch.float64)
        action = torch.zeros(env.num_envs, 12, dtype=env.action_spec.dtype)
        for _ in range(steps):
            td["action"] = action
            _, td = env.step_and_maybe_reset(td)
        base_z = env.sim.qpos[:, 2].to(torch.float64).cpu()
        out[name] = {"spawn_z": spawn[:, 2].double(), "ray_z": rays, "base_z": base_z, "scandots": scandots,
                     "rows": env.terrain_levels.clone()}
        print(f"[{name}] rows {env.terrain_levels.tolist()}: ground at spawn {spawn[:, 2].tolist()} m,"
              f" ray cast in each simulation {[round(float(r), 3) for r in rays]} m,"
              f" base after {steps} steps {[round(float(z), 3) for z in base_z]} m")
        env.close()
    lift = out["descent"]["base_z"] - out["flat"]["base_z"]
    print(f"the plateau lifts the standing robots by {[round(float(v), 3) for v in lift]} m; scandots differ in"
          f" {int((out['descent']['scandots'] != out['flat']['scandots']).any(-1).sum())} of 4 envs")
    return out


if __name__ == "__main__":
    grid_summary()
    env_comparison()
