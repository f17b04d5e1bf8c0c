"""The teacher recipe's whole-iteration throughput beside its collection alone, and the update's FLOP bound.

Runs ``recipes/ppo_teacher.py``'s own ``train`` (the quick start's configuration unless
overrides say otherwise) for ``--iterations`` iterations in this process, with the CSV
logger in a temporary folder, and prints per iteration, after ``--warmup`` of them:

* ``collect``: env steps per second of the collection alone (what the recipe logs as
  ``time/collect_steps_per_s``);
* ``iteration``: env steps per second of the whole iteration, collection plus GAE,
  PPO update and metrics (``time/steps_per_s``), the figure a user waits on.

Then it measures what one sample of the update costs: the forward and backward pass of
one minibatch through the teacher's loss (the actor with its MoE, critic, scandot,
physics and velocity encoders) counted by ``torch.utils.flop_counter.FlopCounterMode``
(matmul FLOPs; elementwise work is not counted, so the bound is optimistic), and the
sgemm rate of this machine at the update's thread count (a square float32 matmul of
the update's widths). ``bound`` is FLOPs per sample-pass / that rate; ``measured`` is the
update's time per sample-pass (epochs x samples) in the timed iterations.

    python scripts/ppo_throughput.py                              # the quick start (model=moe, env=small)
    python scripts/ppo_throughput.py --iterations 12 update_threads=1 algo.epochs=5
    python scripts/ppo_throughput.py model=mlp_large env.num_envs=256

Time it on an otherwise idle machine: it is a wall-clock figure.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from ppo_iteration_benchmark import load_or_collect, load_recipe, load_recipe_config  # noqa: E402


def sgemm_rate(threads: int, size: int = 768, seconds: float = 1.0) -> float:
    """float32 GFLOP/s of a ``size`` square matmul on ``threads`` intra-op threads (best of repeated timings)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(size, size), torch.randn(size, size)
        for _ in range(3):
            a @ b
        best, start = float("inf"), time.perf_counter()
        while time.perf_counter() - start < seconds:
            t0 = time.perf_counter()
            for _ in range(10):
                a @ b
            best = min(best, (time.perf_counter() - t0) / 10)
        return 2 * size**3 / best / 1e9
    finally:
        torch.set_num_threads(before)


def update_flops_per_sample(cfg: Any) -> float:
    """Matmul FLOPs of the teacher loss's forward and backward pass, per sample of a minibatch."""
    from torch.utils.flop_counter import FlopCounterMode

    from parkour_torchrl.objectives import TeacherPPOLoss, total_loss

    model, batch, _ = load_or_collect(cfg, None)
    flat = batch.reshape(-1)
    algo = cfg.algo
    loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                          velocity_estimator=model.velocity_estimator, roa_max_coeff=algo.roa_max_coeff,
                          roa_start=algo.roa_start, roa_ramp=algo.roa_ramp)
    size = flat.shape[0] // algo.num_minibatches
    minibatch = flat[:size].select(*loss.minibatch_keys)
    counter = FlopCounterMode(display=False)
    with counter:
        total_loss(loss(minibatch)).backward()
    return counter.get_total_flops() / size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3, help="iterations left out of the medians")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the recipe (model=moe is the default)")
    args = parser.parse_args(argv)
    if args.iterations <= args.warmup:
        parser.error(f"--iterations ({args.iterations}) must exceed --warmup ({args.warmup})")
    overrides = [o for o in args.overrides if not o.startswith(("model=", "env="))]
    model = next((o.split("=", 1)[1] for o in args.overrides if o.startswith("model=")), "moe")
    env = next((o.split("=", 1)[1] for o in args.overrides if o.startswith("env=")), "small")
    cfg = load_recipe_config(model, env, [*overrides, f"algo.max_iterations={args.iterations}", "logger=csv",
                                          "algo.max_minutes=null"])
    recipe = load_recipe()
    with tempfile.TemporaryDirectory() as run_dir:
        result = recipe.train(cfg, run_dir)
    rows = result["history"][args.warmup:]
    collect = [r["time/collect_steps_per_s"] for r in rows]
    whole = [r["time/steps_per_s"] for r in rows]
    frames = cfg.env.num_envs * cfg.algo.steps_per_env
    update_s = [frames / w - frames / c for w, c in zip(whole, collect)]
    threads = cfg.get("update_threads") or cfg.torch_threads or torch.get_num_threads()
    print(f"model={model} env={env} {cfg.env.num_envs} envs x {cfg.algo.steps_per_env} steps = {frames} frames, "
          f"{cfg.algo.epochs} epochs x {cfg.algo.num_minibatches} minibatches, torch_threads={cfg.torch_threads}, "
          f"update_threads={cfg.get('update_threads')}; iterations {args.warmup + 1}-{args.iterations}")
    fmt = lambda v: f"min {min(v):,.0f} median {statistics.median(v):,.0f} max {max(v):,.0f}"  # noqa: E731
    print(f"collect   env steps/s: {fmt(collect)}")
    print(f"iteration env steps/s: {fmt(whole)}")
    flops = update_flops_per_sample(cfg)
    rate = sgemm_rate(threads)
    measured = statistics.median(update_s) / (frames * cfg.algo.epochs)
    print(f"update per sample-pass: measured {measured * 1e6:.1f} us; bound {flops / rate / 1e3:.1f} us "
          f"({flops / 1e6:.2f} MFLOP forward+backward at {rate:.0f} GFLOP/s sgemm on {threads} thread(s)); "
          f"measured/bound {measured / (flops / rate / 1e9):.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
