"""The smoke stage of ``scripts/gpu_check.sh``: does the CUDA path run at all, in about a minute.

    python scripts/gpu_smoke.py OUT.json [--device cuda] [--num-envs 64] [--steps 20] [--camera-envs 8]

In order, each part recorded in OUT.json as it finishes (a part that raises is
recorded with its error and the next one runs):

1. ``warp``: ``warp.init()``, the device Warp sees and whether its memory pool is on
   (CUDA graphs of mujoco-warp need it);
2. ``paper_grid``: a ``num_envs``-env ParkourEnv on the paper's grid (10 x 40, EP's
   roughness: height-field tiles) on mujoco_warp, ``steps`` random-action steps with
   the CUDA graph and the same steps on a backend without it (the same seed and actions):
   seconds, diverged counts, overflows, whether the two agree;
3. ``depth``: a ``camera_envs``-env ParkourEnv with the depth camera, reset and five
   steps: the image's shape, finiteness and the share of far pixels.

On a CPU (``--device cpu``) the same parts run on Warp's CPU kernels (no graph):
``scripts/gpu_check.sh``'s rehearsal.
"""

from __future__ import annotations

import argparse
import json
import time
import traceback
from pathlib import Path

import torch

PAPER_TERRAIN = {"num_rows": 10, "num_cols": 40, "types": ("pads", "hurdle", "flat", "step", "gap"),
                 "weights": (0.2, 0.2, 0.2, 0.2, 0.2), "tile_length": 18.0, "tile_width": 4.0,
                 "horizontal_scale": 0.05, "roughness": (0.02, 0.06)}


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def part_warp(device: str) -> dict:
    import warp as wp

    wp.init()
    target = "cpu" if device == "cpu" else str(torch.device(device) if ":" in device else "cuda:0")
    out = {"warp": wp.__version__, "device": str(wp.get_device(target))}
    if target != "cpu":
        out["mempool"] = bool(wp.is_mempool_enabled(target))
        out["name"] = torch.cuda.get_device_name()
    return out


def _rollout(env, steps: int, seed: int) -> dict:
    gen = torch.Generator(device=env.device).manual_seed(seed)
    td = env.reset()
    low, high = env.action_spec.space.low, env.action_spec.space.high
    _synchronize(env.device)
    start = time.perf_counter()
    for _ in range(steps):
        td.set("action", low + (high - low) * torch.rand(low.shape, generator=gen, device=env.device))
        _, td = env.step_and_maybe_reset(td)
    _synchronize(env.device)
    return {"seconds": time.perf_counter() - start, "diverged": env.num_diverged,
            "overflows": getattr(env.sim, "overflows", None), "qpos": env.sim.qpos.double().cpu()}


def part_paper_grid(device: str, num_envs: int, steps: int, rows: int = 10, cols: int = 40) -> dict:
    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.sim.backends import make_backend
    from parkour_torchrl.envs.parkour_env import PER_ENV_FIELDS, compose_model
    from parkour_torchrl.terrain import TerrainConfig, TerrainGrid

    grid = TerrainGrid(TerrainConfig(**{**PAPER_TERRAIN, "num_rows": rows, "num_cols": cols}), seed=0)
    out = {}
    for label, graph in (("graph", True), ("eager", False)):
        start = time.perf_counter()
        sim = make_backend("mujoco_warp", compose_model(grid), num_envs, per_env_fields=PER_ENV_FIELDS,
                           device=device, cuda_graph=graph)
        env = ParkourEnv(num_envs=num_envs, terrain=grid, backend=sim, device=device, seed=0)
        built = time.perf_counter() - start
        run = _rollout(env, steps, seed=1)
        run.update(build_seconds=built, uses_graph=bool(sim._use_graph), device=str(sim.device))
        out[label] = run
    a, b = out["graph"].pop("qpos"), out["eager"].pop("qpos")
    out["max_qpos_difference"] = float((a - b).abs().nan_to_num(float("inf")).max())
    return out


def part_depth(device: str, num_envs: int) -> dict:
    from parkour_torchrl.envs import ParkourEnv

    env = ParkourEnv(num_envs=num_envs, terrain={"num_rows": 2, "num_cols": 4}, backend="mujoco_warp",
                     device=device, depth_camera=True, seed=0)
    run = _rollout(env, 5, seed=2)
    depth = env.depth_camera.render()
    return {"seconds": run["seconds"], "shape": list(depth.shape), "device": str(depth.device),
            "finite": bool(torch.isfinite(depth).all()),
            "far_fraction": float((depth >= env.depth_camera.config.far).float().mean())}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--camera-envs", type=int, default=8)
    parser.add_argument("--rows", type=int, default=10, help="terrain rows of the paper grid (10)")
    parser.add_argument("--cols", type=int, default=40, help="terrain columns of the paper grid (40)")
    args = parser.parse_args(argv)
    path = Path(args.out)
    result: dict = {"device": args.device}
    parts = (("warp", lambda: part_warp(args.device)),
             ("paper_grid", lambda: part_paper_grid(args.device, args.num_envs, args.steps, args.rows, args.cols)),
             ("depth", lambda: part_depth(args.device, args.camera_envs)))
    for name, run in parts:
        start = time.perf_counter()
        try:
            result[name] = {"ok": True, **run()}
        except Exception as error:  # recorded; the next part still runs
            result[name] = {"ok": False, "error": f"{type(error).__name__}: {error}",
                            "traceback": traceback.format_exc(limit=8)}
        result[name]["wall_seconds"] = time.perf_counter() - start
        path.write_text(json.dumps(result, indent=1))  # what finished survives a timeout
        print(f"smoke {name}: {'ok' if result[name]['ok'] else result[name]['error']} "
              f"({result[name]['wall_seconds']:.1f} s)", flush=True)
    return result


if __name__ == "__main__":
    main()
