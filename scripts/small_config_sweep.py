"""Which settings of the small CPU run learn the most per wall-clock minute.

Runs ``recipes/ppo_teacher.py`` for each candidate setting and seed for the same
wall-clock budget, two runs at a time (the machine's two cores, so that every run
shares the machine the same way), stops each with Ctrl-C at its budget (the recipe
then keeps ``last.pt`` of the last completed iteration) and prints, per candidate, the
mean over seeds of what the run reached: env steps, iterations, the mean episode
return and ``tracking_goal_vel`` of its last 10 iterations, and the share of
iterations whose learning rate sat at ``algo.min_lr``.

    python scripts/small_config_sweep.py --minutes 7 --seeds 0 1 2 --out outputs/sweep

The checkpoints stay in ``<out>/<candidate>/seed<k>/``. ``--evaluate`` then runs each
run's ``last.pt`` deterministically (``parkour_torchrl.eval.evaluate_locomotion``: its
mean action for one 10 s episode per env, the training env with the run's seed) and zero
actions on the same envs, and prints forward distance and falls per candidate:

    python scripts/small_config_sweep.py --evaluate --out outputs/sweep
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


def evaluate(out: Path, candidates: list[str], seeds: list[int], seconds: float = 10.0) -> None:
    import torch
    from torchrl.envs import TransformedEnv

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.eval import evaluate_locomotion, training_env_kwargs, zero_action_policy
    from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms
    from parkour_torchrl.utils import load_checkpoint

    torch.set_num_threads(1)
    rows: dict[str, list[dict[str, float]]] = {}
    for seed in seeds:
        baseline_done = False
        for name in candidates:
            path = out / name / f"seed{seed}" / "checkpoints" / "last.pt"
            kwargs = training_env_kwargs(load_checkpoint(path), path=path)
            kwargs.update(num_envs=128, random_initial_episode_length=False, episode_length_s=seconds)
            make_env = lambda: TransformedEnv(ParkourEnv(seed=seed, **kwargs), teacher_env_transforms(noise=False))  # noqa: E731
            policies = [(name, TeacherModel.from_checkpoint(path).policy)]
            if not baseline_done:
                policies.append(("zero actions", zero_action_policy()))
                baseline_done = True
            for label, policy in policies:
                mean = evaluate_locomotion(make_env, policy, seconds=seconds, seed=seed)["mean"]
                rows.setdefault(label, []).append(mean)
                print(f"{label} seed {seed}: {json.dumps(mean)}", flush=True)
    print(f"\n| policy ({seconds:g} s, 128 envs, seeds {seeds}) | forward distance (m) | falls | time survived (s) |")
    print("|---|---:|---:|---:|")
    for label, means in rows.items():
        fd = [m["forward_distance"] for m in means]
        print(f"| {label} | {np.mean(fd):.2f} ({min(fd):.2f}-{max(fd):.2f}) | {np.mean([m['fall_fraction'] for m in means]):.0%} | "
              f"{np.mean([m['time_survived'] for m in means]):.1f} |")
    (out / "evaluation.json").write_text(json.dumps(rows, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=7.0, help="wall-clock budget of each run")
    parser.add_argument("--iterations", type=int, default=100000,
                        help="iteration budget of each run (a fair budget where the runs share a loaded machine)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES),
                        help=f"names of CANDIDATES ({', '.join(CANDIDATES)}) or of --define'd ones")
    parser.add_argument("--define", action="append", default=[], metavar="NAME=OVERRIDE[,OVERRIDE...]",
                        help="a candidate of your own: its name and its Hydra overrides, comma-separated")
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "sweep")
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--single-thread", action="store_true",
                        help="env.num_threads=1 torch_threads=1 update_threads=1 in every run: on a machine shared with other jobs, "
                             "fine-grained thread barriers stall at every time slice they lose")
    parser.add_argument("--evaluate", action="store_true", help="evaluate the runs in --out instead of training")
    args = parser.parse_args()
    for spec in args.define:
        name, _, overrides = spec.partition("=")
        CANDIDATES[name] = [o for o in overrides.split(",") if o]
    unknown = [c for c in args.candidates if c not in CANDIDATES]
    if unknown:
        parser.error(f"unknown candidates {unknown}; known: {sorted(CANDIDATES)}")
    if args.evaluate:
        evaluate(args.out, args.candidates, args.seeds)
        return

    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(c, s) for s in args.seeds for c in args.candidates]
    running: list[tuple[str, int, subprocess.Popen, float]] = []
    results: dict[str, list[dict[str, float]]] = {c: [] for c in args.candidates}
    while jobs or running:
        while jobs and len(running) < args.parallel:
            name, seed = jobs.pop(0)
            run_dir = args.out / name / f"seed{seed}"
            cmd = [sys.executable, str(ROOT / "recipes" / "ppo_teacher.py"), "model=moe", f"seed={seed}",
                   f"algo.max_iterations={args.iterations}", "logger=csv", f"hydra.run.dir={run_dir}", *CANDIDATES[name]]
            if args.single_thread:
                cmd += ["env.num_threads=1", "torch_threads=1", "update_threads=1"]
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
                if proc.returncode not in (0, 130):
                    print(f"failed {name} seed {seed} (exit {proc.returncode}): see {args.out / f'{name}_seed{seed}.log'}",
                          flush=True)
                    continue
                row = summarise(args.out / name / f"seed{seed}", "ppo_teacher_moe", min_lr)
                results[name].append(row)
                print(f"finished {name} seed {seed}: {json.dumps(row)}", flush=True)

    print(f"\n| candidate ({args.minutes:g} min per run, seeds {args.seeds}) | iterations | env steps | "
          "return, last 10 | tracking_goal_vel, last 10 | lr at floor |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, rows in results.items():
        if not rows:
            continue
        mean = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
        spread = {k: (min(r[k] for r in rows), max(r[k] for r in rows)) for k in rows[0]}
        print(f"| {name} | {mean['iterations']:.0f} | {mean['env_steps']:,.0f} | {mean['return_last10']:.3f} "
              f"({spread['return_last10'][0]:.3f}-{spread['return_last10'][1]:.3f}) | "
              f"{mean['tracking_goal_vel_last10']:.4f} | {mean['lr_at_floor']:.2f} |")
    (args.out / "summary.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
