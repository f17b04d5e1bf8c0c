"""Depth images per second of :class:`DepthCamera` against the bound set by the ray cast alone.

For each batch size the script builds a :class:`ParkourEnv`, walks it a few random
policy steps (robots in varied poses on their tiles), and times, alternating in short
repeats so that a change in a shared machine's load hits both:

* ``camera``: :meth:`DepthCamera.render` of every env: the mount poses into world
  rays, the backend's ray cast, the z-depth image;
* ``bound``: a bare backend of the same kind over the same model, on the same tiles
  and in the same state, casting the same rays (computed once beforehand) through
  :meth:`SimBackend.cast_rays`: for ``mujoco_batch`` one ``Batch.ray`` call (the
  tensors are zero-copy numpy views), for ``mujoco_warp`` one ``mjw.rays`` kernel.

It prints both rates (images/s, medians over repeats) and their ratio, and, with
``--env-steps`` > 0, the env steps/s of the same env with the camera on
(``ParkourEnv(depth_camera=True)``: a capture every 5 policy steps, and one per reset)
and off, under a uniform random policy.

Run::

    python -m parkour_torchrl.benchmarks.sensors                      # 64 and 192 envs, mujoco_batch
    python -m parkour_torchrl.benchmarks.sensors --backend mujoco_warp --device cuda
    python -m parkour_torchrl.benchmarks.sensors --num-envs 192 --repeats 9 --threads 2
"""

from __future__ import annotations

import argparse
import json
import statistics

import torch

from parkour_torchrl.benchmarks.envs import bare_backend, time_env, timed
from parkour_torchrl.envs.parkour_env import ParkourEnv
from parkour_torchrl.sensors.depth_camera import DepthCamera
from parkour_torchrl.sim.backends import BACKENDS


def _env_rates(args: argparse.Namespace, n: int, off: ParkourEnv) -> tuple[float, float]:
    """Env steps/s with the camera on and off (``off`` is the env built above), alternating repeats."""
    on = ParkourEnv(num_envs=n, terrain={"num_rows": args.rows, "num_cols": args.cols}, num_threads=args.threads,
                    seed=0, backend=args.backend, device=args.device, depth_camera=True)
    tds = {}
    for env in (on, off):
        gen = torch.Generator(device=env.device).manual_seed(1)
        tds[id(env)] = (gen, time_env(env, env.reset(), 5, gen)[1])  # warm-up
    times: dict[int, list[float]] = {id(on): [], id(off): []}
    for _ in range(args.repeats):
        for env in (on, off):
            gen, td = tds[id(env)]
            seconds, td = time_env(env, td, args.env_steps, gen)
            tds[id(env)] = (gen, td)
            times[id(env)].append(seconds)
    return tuple(n * args.env_steps / statistics.median(times[id(env)]) for env in (on, off))


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64, 192])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="simulation threads (0: all CPUs)")
    parser.add_argument("--rows", type=int, default=10, help="terrain rows")
    parser.add_argument("--cols", type=int, default=10, help="terrain columns")
    parser.add_argument("--backend", choices=BACKENDS, default="mujoco_batch")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (mujoco_warp)")
    parser.add_argument("--env-steps", type=int, default=10,
                        help="policy steps per repeat of the camera-on/off env timing (0: skip it)")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    results = []
    print(f"{'envs':>6} {'backend':>13} {'device':>7} {'threads':>7} {'camera images/s':>16} "
          f"{'bound images/s':>15} {'ratio':>6} {'env steps/s on':>15} {'off':>8}")
    for n in args.num_envs:
        env = ParkourEnv(num_envs=n, terrain={"num_rows": args.rows, "num_cols": args.cols}, num_threads=args.threads,
                         seed=0, backend=args.backend, device=args.device)
        gen = torch.Generator(device=env.device).manual_seed(0)
        time_env(env, env.reset(), 20, gen)  # robots in motion, some fallen and reset
        camera = DepthCamera(env.sim, generator=torch.Generator().manual_seed(0))
        bare = bare_backend(env)
        origins, directions = camera.world_rays()
        origins, directions = origins.clone(), directions.clone()

        def bound():
            bare.cast_rays(origins, directions, exclude_tree=camera.body_id)

        camera.render()  # warm-up: kernel loads, the ray groups
        bound()
        device = env.sim.device
        camera_times, bound_times = [], []
        for _ in range(args.repeats):
            camera_times.append(timed(camera.render, device)[0])
            bound_times.append(timed(bound, device)[0])
        camera_rate = n / statistics.median(camera_times)
        bound_rate = n / statistics.median(bound_times)
        row = {"num_envs": n, "backend": env.backend, "device": str(device),
               "threads": getattr(env.sim, "num_threads", 0), "height": camera.config.height,
               "width": camera.config.width, "camera_images_per_s": camera_rate, "bound_images_per_s": bound_rate,
               "ratio": camera_rate / bound_rate, "repeats": args.repeats}
        del bare, camera
        on, off = _env_rates(args, n, env) if args.env_steps > 0 else (None, None)
        row["env_steps_per_s_camera_on"], row["env_steps_per_s_camera_off"] = on, off
        del env
        results.append(row)
        rates = f" {on:>15.1f} {off:>8.1f}" if on is not None else ""
        print(f"{n:>6} {row['backend']:>13} {row['device']:>7} {row['threads']:>7} {camera_rate:>16.1f} "
              f"{bound_rate:>15.1f} {row['ratio']:>6.2f}{rates}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return results


if __name__ == "__main__":
    main()
