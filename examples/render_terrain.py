"""Render the default parkour terrain grid to a PNG.

Top: the height map of the whole grid seen from above, goals marked (start in
green, obstacle goals in white, final goal in red). Below: offscreen MuJoCo
renders of one tile of every terrain type, built exactly as a simulation
carries it (the tile's pool of boxes plus the safety floor).

Usage::

    MUJOCO_GL=egl python examples/render_terrain.py [--out outputs/terrain.png] [--seed 0] [--row 7]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering without a display

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from parkour_torchrl.terrain import TerrainConfig, TerrainGrid  # noqa: E402


def render_tile(grid: TerrainGrid, row: int, col: int, width: int = 480, height: int = 300) -> np.ndarray:
    """An RGB image of tile (row, col) as one simulation holds it, goals as spheres."""
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = width
    spec.visual.global_.offheight = height
    grid.add_to_spec(spec, row, col)
    goals = grid.goals[row, col].numpy()
    for k, goal in enumerate(goals):
        color = (0.1, 0.8, 0.1, 1) if k == 0 else (0.9, 0.1, 0.1, 1) if k == len(goals) - 1 else (1, 1, 1, 1)
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.08, 0, 0], pos=goal + [0, 0, 0.08],
                                rgba=color, contype=0, conaffinity=0)
    spec.worldbody.add_light(pos=[*goals[3, :2], 10.0], dir=[0.3, 0.2, -1.0], diffuse=[0.7, 0.7, 0.7],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    model = spec.compile()
    # colour boxes by their top height: pit floors dark, ground grey, obstacles warm
    fields = grid.tile_geoms([row], [col])
    tops = fields["pos"][0, :, 2] + fields["size"][0, :, 2]
    for i, top in enumerate(tops):
        gid = model.geom(f"terrain_{i}").id
        if top < -0.05:
            model.geom_rgba[gid] = (0.25, 0.22, 0.3, 1)
        elif top < 0.05:
            model.geom_rgba[gid] = (0.6, 0.6, 0.6, 1)
        else:
            shade = min(1.0, top / 1.0)
            model.geom_rgba[gid] = (0.95, 0.65 - 0.4 * shade, 0.2, 1)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    cfg = grid.cfg
    # seen from behind the start, off to the robot's right, looking along +x
    camera.lookat[:] = [(row + 0.5) * cfg.tile_length, (col + 0.5) * cfg.tile_width, 0.0]
    camera.distance = 0.8 * cfg.tile_length
    camera.azimuth = 35.0
    camera.elevation = -35.0
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.update_scene(data, camera)
        return renderer.render()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="outputs/terrain.png", help="PNG to write")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--row", type=int, default=None, help="row of the rendered tiles (default: the top row)")
    args = parser.parse_args()

    start = time.perf_counter()
    grid = TerrainGrid(TerrainConfig(), seed=args.seed)
    built = time.perf_counter() - start
    row = grid.num_rows - 1 if args.row is None else args.row
    first_col = {t: grid.col_types.index(t) for t in dict.fromkeys(grid.col_types)}

    fig = plt.figure(figsize=(16, 4 + 3 * ((len(first_col) + 2) // 3)))
    grid_spec = fig.add_gridspec(1 + (len(first_col) + 2) // 3, 3, height_ratios=[1.6] + [1] * ((len(first_col) + 2) // 3))
    ax = fig.add_subplot(grid_spec[0, :])
    hs = grid.horizontal_scale
    H, W = grid.height_map.shape
    image = ax.imshow(grid.height_map.T.numpy(), origin="lower", cmap="terrain", vmin=-1.0, vmax=1.4,
                      extent=(0, H * hs, 0, W * hs), interpolation="nearest", aspect="auto")
    edges = np.ma.masked_where(~grid.edge_mask.T.numpy(), np.ones((W, H)))
    ax.imshow(edges, origin="lower", cmap="autumn", extent=(0, H * hs, 0, W * hs), interpolation="nearest",
              aspect="auto", alpha=0.9)
    goals = grid.goals.reshape(-1, 8, 3).numpy()
    ax.scatter(goals[:, 1:-1, 0].ravel(), goals[:, 1:-1, 1].ravel(), s=4, c="white", edgecolors="k", linewidths=0.2)
    ax.scatter(goals[:, 0, 0], goals[:, 0, 1], s=9, c="lime", edgecolors="k", linewidths=0.3)
    ax.scatter(goals[:, -1, 0], goals[:, -1, 1], s=9, c="red", edgecolors="k", linewidths=0.3)
    ax.set_yticks([(c + 0.5) * grid.cfg.tile_width for c in range(grid.num_cols)],
                  [f"{c}: {t}" for c, t in enumerate(grid.col_types)], fontsize=7)
    ax.set_xticks([(r + 0.5) * grid.cfg.tile_length for r in range(grid.num_rows)],
                  [f"row {r}\nd={float(d):.2f}" for r, d in enumerate(grid.difficulty)], fontsize=7)
    ax.set_ylabel(f"columns ({grid.cfg.tile_width} m each)")
    ax.set_title(f"height map {H} x {W} cells ({hs} m), edge mask in red; goals: start green, final red")
    fig.colorbar(image, ax=ax, label="height (m)", fraction=0.02, pad=0.01)

    start = time.perf_counter()
    for k, (terrain_type, col) in enumerate(first_col.items()):
        sub = fig.add_subplot(grid_spec[1 + k // 3, k % 3])
        sub.imshow(render_tile(grid, row, col))
        sub.set_title(f"{terrain_type}: tile ({row}, {col}), d={float(grid.difficulty[row]):.2f}", fontsize=9)
        sub.axis("off")
    rendered = time.perf_counter() - start
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}: grid {grid.num_rows} x {grid.num_cols} built in {built:.2f} s, pool size "
          f"{grid.pool_size}, {len(first_col)} tiles rendered in {rendered:.2f} s")


if __name__ == "__main__":
    main()
