"""The student recipe's whole DAgger iteration beside its camera env's own collection, at the same envs.

Two figures from one process, one after the other, on the same configuration
(``conf/student.yaml`` and the overrides; the committed reference teacher unless
``teacher=`` names another):

* ``camera env``: env steps per second of the recipe's env (the head camera, the
  student's proprio and depth transforms) collected by a TorchRL ``Collector`` with a
  policy that writes zero actions and computes nothing: what the simulation, the ray
  casting and the depth pipeline cost alone. Zero actions keep the robots standing, so
  no episode resets: the env's fastest case, the strictest bound;
* ``iteration``: env steps per second of ``recipes/student.py``'s own ``train`` over
  whole iterations, wall clock between consecutive iterations' logs: the student's
  collection, the teacher's labels, the DAgger update, the metrics and the checkpoints,
  with the student acting (``algo.teacher_act_iterations=0`` unless an override says
  otherwise: the run's steady state).

Each is the median over ``--iterations`` batches of ``env.num_envs x algo.steps_per_env``
frames after ``--warmup``; ``ratio`` is iteration / camera env (the issue's target: >= 0.5).

    python scripts/dagger_throughput.py                          # 16 envs (the recipe's default)
    python scripts/dagger_throughput.py --iterations 6 env.num_envs=64

Time it on an otherwise idle machine: it is a wall-clock figure.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class _ZeroActions(nn.Module):
    def forward(self, proprio: torch.Tensor) -> torch.Tensor:
        return proprio.new_zeros(*proprio.shape[:-1], 12)


def load_config(overrides: list[str]):
    """``conf/student.yaml`` with ``overrides``, as Hydra composes it for the recipe."""
    from hydra import compose, initialize_config_dir

    from parkour_torchrl.configs import register_configs

    register_configs()  # the dataclass defaults conf/'s YAML builds on

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="student", overrides=overrides)


def load_recipe():
    spec = importlib.util.spec_from_file_location("student_recipe", ROOT / "recipes" / "student.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def camera_env_steps_per_s(cfg, iterations: int, warmup: int) -> list[float]:
    """Env steps/s per batch of the recipe's camera env under zero actions (after ``warmup`` batches)."""
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.envs import TransformedEnv

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.modules.student import StudentModel, load_teacher_checkpoint, student_env_transforms
    from parkour_torchrl.modules.teacher import ACTOR_PROPRIO_KEY

    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    student = StudentModel.from_teacher(load_teacher_checkpoint(cfg.teacher), hidden_size=cfg.student.hidden_size)
    env = TransformedEnv(ParkourEnv(seed=cfg.seed, **{k: v for k, v in cfg.env.items() if k != "name"}),
                         student_env_transforms(student, noise=cfg.noise, depth_mode=cfg.depth_mode,
                                                depth_seed=cfg.seed))
    frames = cfg.env.num_envs * cfg.algo.steps_per_env
    policy = TensorDictModule(_ZeroActions(), in_keys=[ACTOR_PROPRIO_KEY], out_keys=["action"])
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames * (iterations + warmup),
                          auto_register_policy_transforms=False)
    rates, t0 = [], time.perf_counter()
    try:
        for _ in collector:
            t1 = time.perf_counter()
            rates.append(frames / (t1 - t0))
            t0 = time.perf_counter()
    finally:
        collector.shutdown()
        env.close()
    return rates[warmup:]


def iteration_steps_per_s(cfg, iterations: int, warmup: int) -> tuple[list[float], list[dict[str, float]]]:
    """Env steps/s of ``recipes/student.py``'s whole iterations (wall clock between logs), and their figures."""
    recipe = load_recipe()
    stamps, real_log = [], recipe.log_metrics

    def stamped(*args, **kwargs):
        stamps.append(time.perf_counter())
        return real_log(*args, **kwargs)

    recipe.log_metrics = stamped
    with tempfile.TemporaryDirectory() as run_dir:
        result = recipe.train(cfg, run_dir)
    frames = cfg.env.num_envs * cfg.algo.steps_per_env
    # an iteration's log comes after its collection and update and before its checkpoint: the gap
    # between two logs is one whole iteration (the first one's start is not stamped)
    rates = [frames / (b - a) for a, b in zip(stamps, stamps[1:])]
    return rates[max(warmup - 1, 0):], result["history"][warmup:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=8, help="timed batches of each")
    parser.add_argument("--warmup", type=int, default=2, help="batches left out of the medians")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/student.yaml")
    args = parser.parse_args(argv)
    if args.iterations < 1 or args.warmup < 1:
        parser.error(f"--iterations ({args.iterations}) and --warmup ({args.warmup}) must be >= 1")
    from parkour_torchrl.utils import REFERENCE_TEACHER
    from parkour_torchrl.utils.allocator import keep_freed_memory

    keep_freed_memory()  # as the recipe does: the camera env alone gets the same allocator as the iteration
    overrides = [o for o in args.overrides if not o.startswith("teacher=")]
    teacher = next((o.split("=", 1)[1] for o in args.overrides if o.startswith("teacher=")), str(REFERENCE_TEACHER))
    fixed = [f"teacher={teacher}", "logger=csv", "algo.max_minutes=null",
             f"algo.max_iterations={args.iterations + args.warmup}"]
    if "teacher_act_iterations" in load_config([]).algo and not any("teacher_act_iterations" in o for o in overrides):
        fixed.append("algo.teacher_act_iterations=0")  # the steady state: the student acts
    cfg = load_config([*fixed, *overrides])
    env_rates = camera_env_steps_per_s(cfg, args.iterations, args.warmup)
    whole, history = iteration_steps_per_s(cfg, args.iterations, args.warmup)
    frames = cfg.env.num_envs * cfg.algo.steps_per_env
    fmt = lambda v: f"min {min(v):,.0f} median {statistics.median(v):,.0f} max {max(v):,.0f}"  # noqa: E731
    print(f"{cfg.env.num_envs} envs x {cfg.algo.steps_per_env} steps = {frames} frames, teacher={teacher}, "
          f"torch_threads={cfg.torch_threads}, update_threads={cfg.get('update_threads')}; "
          f"{args.iterations} timed batches of each after {args.warmup}")
    print(f"camera env       env steps/s: {fmt(env_rates)}")
    print(f"iteration        env steps/s: {fmt(whole)}")
    collect = [r["time/collect_steps_per_s"] for r in history]
    train_s = [r["time/train_s"] for r in history]
    print(f"  of which: student collection {fmt(collect)} env steps/s; update median {statistics.median(train_s):.2f} s")
    print(f"ratio iteration / camera env: {statistics.median(whole) / statistics.median(env_rates):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
