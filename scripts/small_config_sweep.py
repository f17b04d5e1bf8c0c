"""Which settings of the small CPU run learn the most per wall-clock minute.

Runs ``recipes/ppo_teacher.py`` for each candidate setting and seed for the same
wall-clock budget, two runs at a time (the machine's two cores, so that every run
shares the machine the same way), stops each with Ctrl-C at its budget (the recipe
then keeps ``last.pt`` of the last completed iteration) and prints, per candidate, the
mean over seeds of what the run reached: env steps, iterations, the mean episode
return and ``tracking_goal_vel`` of its last 10 iterations, and the share of
iterations whose learning rate sat at ``algo.min_lr``.

    python scripts/small_config_sweep.py --minutes 7 --seeds 0 1 2 --out outputs/sweep

The checkpoints stay in ``<out>/<candidate>/seed<k>/`` for a deterministic evaluation
(``python recipes/evaluate.py checkpoint=...``).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from parkour_torchrl.eval import read_scalars  # noqa: E402

CANDIDATES: dict[str, list[str]] = {
    "today": [],
    "min_lr_1e-4": ["algo.min_lr=1e-4"],
    "minibatches_2": ["algo.num_minibatches=2"],
    "envs_256": ["env.num_envs=256"],
}


def summarise(run_dir: Path, exp_name: str, min_lr: float) -> dict[str, float]:
    scalars = read_scalars(run_dir / "csv" / exp_name / "scalars")
    tail = lambda name: float(np.mean(scalars[name][-10:, 1])) if name in scalars else float("nan")  # noqa: E731
    lr = scalars.get("train/lr")
    return {
        "iterations": float(len(scalars["train/lr"])) if lr is not None else 0.0,
        "env_steps": float(scalars["time/env_steps"][-1, 1]) if "time/env_steps" in scalars else 0.0,
        "return_last10": tail("episode/return"),
        "tracking_goal_vel_last10": tail("reward_terms/tracking_goal_vel"),
        "lr_at_floor": float(np.mean(lr[:, 1] <= min_lr * 1.0001)) if lr is not None else float("nan"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=7.0, help="wall-clock budget of each run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES))
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "sweep")
    parser.add_argument("--parallel", type=int, default=2)
    args = parser.parse_args()

    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(c, s) for s in args.seeds for c in args.candidates]
    running: list[tuple[str, int, subprocess.Popen, float]] = []
    results: dict[str, list[dict[str, float]]] = {c: [] for c in args.candidates}
    while jobs or running:
        while jobs and len(running) < args.parallel:
            name, seed = jobs.pop(0)
            run_dir = args.out / name / f"seed{seed}"
            cmd = [sys.executable, str(ROOT / "recipes" / "ppo_teacher.py"), "model=moe", f"seed={seed}",
                   "algo.max_iterations=100000", "logger=csv", f"hydra.run.dir={run_dir}", *CANDIDATES[name]]
            log = open(args.out / f"{name}_seed{seed}.log", "w")
            running.append((name, seed, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT),
                            time.monotonic()))
            print(f"started {name} seed {seed}", flush=True)
        time.sleep(2)
        for entry in list(running):
            name, seed, proc, started = entry
            if proc.poll() is None and time.monotonic() - started > args.minutes * 60:
                proc.send_signal(signal.SIGINT)  # the recipe's clean stop: last.pt, loggers, plot
                proc.wait(timeout=300)
            if proc.poll() is not None:
                running.remove(entry)
                min_lr = 1e-4 if name == "min_lr_1e-4" else 1e-5
                row = summarise(args.out / name / f"seed{seed}", "ppo_teacher_moe", min_lr)
                results[name].append(row)
                print(f"finished {name} seed {seed}: {json.dumps(row)}", flush=True)

    print(f"\n| candidate ({args.minutes:g} min per run, seeds {args.seeds}) | iterations | env steps | "
          "return, last 10 | tracking_goal_vel, last 10 | lr at floor |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, rows in results.items():
        mean = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
        spread = {k: (min(r[k] for r in rows), max(r[k] for r in rows)) for k in rows[0]}
        print(f"| {name} | {mean['iterations']:.0f} | {mean['env_steps']:,.0f} | {mean['return_last10']:.3f} "
              f"({spread['return_last10'][0]:.3f}-{spread['return_last10'][1]:.3f}) | "
              f"{mean['tracking_goal_vel_last10']:.4f} | {mean['lr_at_floor']:.2f} |")
    (args.out / "summary.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
