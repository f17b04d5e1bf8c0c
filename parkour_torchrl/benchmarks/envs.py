"""Env steps per second of :class:`ParkourEnv` against the bound set by the physics alone.

For each batch size the script times ``ParkourEnv.step_and_maybe_reset`` under a
uniform random policy (so partial resets and curriculum moves are included), then
steps a bare backend of the same kind over the same ``mj_model`` (``mujoco.batch`` or
mujoco-warp), on the same tiles, from the same state, for the same number of substeps in
one call (no Python in between). The two alternate in short repeats, so that a change in the load of a shared
machine hits both; it prints both rates (medians over repeats), their ratio, and the
share of the env's own step time spent inside the physics call (the same trajectory,
so it does not depend on how closely the bare run's states match the env's).

Run::

    python -m parkour_torchrl.benchmarks.envs                 # 64, 256, 1024 envs
    python -m parkour_torchrl.benchmarks.envs --num-envs 256 --steps 50 --repeats 9
    python -m parkour_torchrl.benchmarks.envs --num-envs 256 --roughness 0.02 0.06   # paper.yaml's ground
    python -m parkour_torchrl.benchmarks.envs --backend mujoco_warp --device cuda --num-envs 1024 4096 8192
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any, Callable

import torch
from tensordict import TensorDictBase

from parkour_torchrl.envs.parkour_env import PER_ENV_FIELDS, ParkourEnv
from parkour_torchrl.robots import go2
from parkour_torchrl.sim.backends import BACKENDS, make_backend


def synchronize(device: torch.device) -> None:
    """Wait for the work queued on ``device`` (CUDA runs asynchronously; the CPU needs no wait)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn: Callable[[], Any], device: torch.device) -> tuple[float, Any]:
    """``(seconds, fn())``: the wall time of ``fn`` including the device work it queued."""
    synchronize(device)
    start = time.perf_counter()
    out = fn()
    synchronize(device)
    return time.perf_counter() - start, out


class _PhysicsClock:
    """Accumulates the seconds an env spends inside its backend's ``step``.

    On CUDA a step only queues its kernels (or replays its graph) and returns: the
    clock waits for the device before it starts (the env's own work queued earlier is
    not physics) and before it reads, so that it times the physics, not its launch.
    Those waits cost the timed env a little (two syncs a step), the price of the share.
    """

    def __init__(self, env: ParkourEnv):
        self.seconds = 0.0
        self._step = env.sim.step
        device = env.sim.device

        def timed(nstep: int):
            synchronize(device)
            start = time.perf_counter()
            try:
                return self._step(nstep)
            finally:
                synchronize(device)
                self.seconds += time.perf_counter() - start

        env.sim.step = timed


def time_env(env: ParkourEnv, td: TensorDictBase, steps: int, generator: torch.Generator) -> tuple[float, TensorDictBase]:
    """Seconds for ``steps`` random-policy steps with auto-reset, continuing from ``td``."""
    low, high = env.action_spec.space.low, env.action_spec.space.high

    def run(td: TensorDictBase = td) -> TensorDictBase:
        for _ in range(steps):
            # drawn where the env lives (the generator's device): a host draw copied per
            # step would time the copy
            td.set("action", low + (high - low) * torch.rand(low.shape, generator=generator, device=generator.device))
            _, td = env.step_and_maybe_reset(td)
        return td

    return timed(run, env.device)


def bare_backend(env: ParkourEnv, **options):
    """A fresh backend of the env's kind over its model, on its tiles and in its current state."""
    sim = env.sim
    bare = make_backend(sim.name, env.mj_model, env.num_envs, per_env_fields=PER_ENV_FIELDS,
                        num_threads=getattr(sim, "num_threads", 0), device=sim.device, **options)
    every = torch.arange(env.num_envs, device=sim.device)
    env.terrain.write_tile_fields(bare, every, env.terrain_levels, env.terrain_cols)
    for name in ("qpos", "qvel", "ctrl"):
        getattr(bare, name).copy_(getattr(sim, name))
    bare.forward(every)
    return bare


def time_physics(env: ParkourEnv, steps: int, bare=None) -> float:
    """Seconds for a bare backend of the env's model to run the same substeps in one call."""
    bare = bare_backend(env) if bare is None else bare
    for name in ("qpos", "qvel", "ctrl"):
        getattr(bare, name).copy_(getattr(env.sim, name))
    # a simulation that fails still cost its time
    return timed(lambda: bare.step(steps * go2.DECIMATION), bare.device)[0]


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64, 256, 1024])
    parser.add_argument("--steps", type=int, default=25, help="policy steps per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=0, help="simulation threads (0: all CPUs)")
    parser.add_argument("--rows", type=int, default=10, help="terrain rows")
    parser.add_argument("--cols", type=int, default=10, help="terrain columns")
    parser.add_argument("--backend", choices=BACKENDS, default="mujoco_batch")
    parser.add_argument("--compile-step-math", action="store_true", help="ParkourEnv(compile_step_math=True)")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (mujoco_warp)")
    parser.add_argument("--roughness", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                        help="EP's roughness range (m), as conf/env/paper.yaml sets it: height-field tiles")
    args = parser.parse_args(argv)
    terrain = {"num_rows": args.rows, "num_cols": args.cols}
    if args.roughness is not None:
        terrain["roughness"] = tuple(args.roughness)
    results = []
    print(f"{'envs':>6} {'threads':>7} {'env steps/s':>12} {'physics steps/s':>16} {'ratio':>6} {'in-env physics share':>21}")
    for n in args.num_envs:
        env = ParkourEnv(num_envs=n, terrain=terrain, num_threads=args.threads, seed=0, backend=args.backend,
                         device=args.device, compile_step_math=args.compile_step_math)
        gen = torch.Generator(device=env.device).manual_seed(0)
        # warm-up into the steady state of falls and partial resets
        _, td = time_env(env, env.reset(), 50, gen)
        clock = _PhysicsClock(env)
        bare = bare_backend(env)
        time_physics(env, args.steps, bare)  # warm-up: kernel loads, and on CUDA the graph capture
        env_times, phys_times, shares = [], [], []
        for _ in range(args.repeats):
            clock.seconds = 0.0
            seconds, td = time_env(env, td, args.steps, gen)
            env_times.append(seconds)
            shares.append(clock.seconds / seconds)
            phys_times.append(time_physics(env, args.steps, bare))
        env_rate = n * args.steps / statistics.median(env_times)
        phys_rate = n * args.steps / statistics.median(phys_times)
        row = {"num_envs": n, "backend": env.backend, "device": str(env.sim.device),
               "threads": getattr(env.sim, "num_threads", 0), "env_steps_per_s": env_rate,
               "physics_steps_per_s": phys_rate, "ratio": env_rate / phys_rate,
               "physics_share": statistics.median(shares), "compile_step_math": args.compile_step_math,
               "steps": args.steps, "repeats": args.repeats}
        results.append(row)
        print(f"{n:>6} {row['threads']:>7} {env_rate:>12.0f} {phys_rate:>16.0f} {row['ratio']:>6.2f}"
              f" {row['physics_share']:>21.2f}", flush=True)
        del env, bare
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return results


if __name__ == "__main__":
    main()
