"""The figures of a ``scripts/gpu_check.sh`` folder against issue 13's targets, as Markdown.

    python scripts/gpu_check_summary.py <out_dir>            # prints, and writes <out_dir>/summary.md

Reads what the check left there: ``system.json``, ``env_benchmark*.json`` (env and
bare-physics steps/s), ``inference.txt`` (paper Table I timings), the training run's
CSV scalars under ``teacher/``, and the evaluation's ``eval/locomotion.json`` and
``eval/evaluation.json`` (the box benchmark). A missing part is reported as not
measured, never filled in.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from parkour_torchrl.eval.curves import read_scalars

# issue 13, on one H100
TARGET_ENV_STEPS_4096 = 200_000
TARGET_TRAIN_STEPS = 100_000
TARGET_RATIO = 0.8


def _load(path: Path) -> Any:
    return json.loads(path.read_text()) if path.is_file() else None


def _mark(ok: bool | None) -> str:
    return "not measured" if ok is None else ("met" if ok else "missed")


def env_section(out: Path) -> list[str]:
    lines = ["## Env steps/s (random actions, paper grid) against bare physics", ""]
    rows = []
    for path in sorted(out.glob("env_benchmark*.json")):
        rows += _load(path) or []
    if not rows:
        return lines + ["not measured", ""]
    lines += ["| envs | compiled step math | env steps/s | bare physics steps/s | ratio |", "|---:|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['num_envs']} | {r.get('compile_step_math', False)} | {r['env_steps_per_s']:,.0f} |"
                     f" {r['physics_steps_per_s']:,.0f} | {r['ratio']:.2f} |")
    at_4096 = [r for r in rows if r["num_envs"] == 4096]
    best = max(at_4096, key=lambda r: r["env_steps_per_s"]) if at_4096 else None
    lines += ["", f"- 4,096 envs >= {TARGET_ENV_STEPS_4096:,} env steps/s: "
              f"{_mark(None if best is None else best['env_steps_per_s'] >= TARGET_ENV_STEPS_4096)}"
              + ("" if best is None else f" ({best['env_steps_per_s']:,.0f})"),
              f"- env/bare-physics ratio >= {TARGET_RATIO} at 4,096: "
              f"{_mark(None if best is None else best['ratio'] >= TARGET_RATIO)}"
              + ("" if best is None else f" ({best['ratio']:.2f})"), ""]
    return lines


def training_section(out: Path) -> list[str]:
    lines = ["## Teacher training at paper scale", ""]
    scalars = list((out / "teacher").glob("csv/*/scalars"))
    if not scalars:
        return lines + ["not measured", ""]
    data = read_scalars(scalars[0])
    steps = data.get("time/steps_per_s")
    if steps is None or len(steps) == 0:
        return lines + ["no iteration completed", ""]
    # the first iterations compile kernels and the CUDA graphs: the steady rate is the median after them
    steady = steps[min(3, len(steps) - 1):, 1]
    rate = statistics.median(steady.tolist())
    env_steps = data["time/env_steps"][-1, 1] if "time/env_steps" in data else float("nan")
    lines += [f"- iterations: {len(steps)}, env steps: {env_steps:,.0f}",
              f"- training env steps/s (collection + PPO), median after the first 3 iterations: {rate:,.0f} "
              f"(target >= {TARGET_TRAIN_STEPS:,}: {_mark(rate >= TARGET_TRAIN_STEPS)})"]
    for key, label in (("terrain/mean_level", "mean terrain level"), ("terrain/max_level", "highest terrain level"),
                       ("episode/return", "mean episode return")):
        if key in data:
            lines.append(f"- {label}, last iteration: {data[key][-1, 1]:.3f}")
    return lines + [""]


def evaluation_section(out: Path) -> list[str]:
    lines = ["## Deterministic evaluation of the trained teacher against zero actions", ""]
    report = _load(out / "eval" / "locomotion.json")
    if report is None:
        return lines + ["not measured", ""]
    lines += ["| | forward distance (m) | falls | time survived (s) | goals reached |", "|---|---:|---:|---:|---:|"]
    for label, result in report["results"].items():
        m = result["mean"]
        lines.append(f"| {label} | {m['forward_distance']:.2f} | {m['fall_fraction']:.0%} | {m['time_survived']:.1f} |"
                     f" {m['goals_reached']:.2f} |")
    return lines + ["", f"{report['env']['num_envs']} envs, {report['results']['policy']['seconds']:g} s, "
                        f"levels {report['results']['policy']['levels']}", ""]


def box_section(out: Path) -> list[str]:
    lines = ["## The box benchmark (paper: the MoE climbs the 32 cm box 10/10)", ""]
    report = _load(out / "eval" / "evaluation.json")
    box = (report or {}).get("box")
    if not box:
        return lines + ["not measured", ""]
    lines += ["| | trials | success (95% interval) | all four feet on top | falls |", "|---|---:|---|---:|---:|"]
    for label, result in box["results"].items():
        m = result["summary"]
        low, high = m["interval"]
        lines.append(f"| {label} | {m['trials']} | {m['successes']}/{m['trials']} ({low:.0%}-{high:.0%}) |"
                     f" {m['reached_top_fraction']:.0%} | {m['fall_fraction']:.0%} |")
    return lines + [""]


def summarize(out: Path) -> str:
    system = _load(out / "system.json") or {}
    lines = ["# GPU check", "", f"- device: {system.get('device', 'unknown')}",
             f"- torch {system.get('torch', '?')}, warp {system.get('warp', '?')}, mujoco {system.get('mujoco', '?')}, "
             f"mujoco-warp {system.get('mujoco_warp', '?')}", f"- date: {system.get('date', '?')}", ""]
    lines += env_section(out)
    inference = out / "inference.txt"
    lines += ["## Inference (paper Table I)", "", "```", inference.read_text().strip() if inference.is_file()
              else "not measured", "```", ""]
    camera = _load(out / "camera_benchmark.json")
    lines += ["## Depth camera (120 x 160, mujoco_warp ray casts)", ""]
    if camera:
        lines += ["```", json.dumps(camera, indent=1), "```", ""]
    else:
        lines += ["not measured", ""]
    lines += training_section(out) + evaluation_section(out) + box_section(out)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    text = summarize(out)
    (out / "summary.md").write_text(text + "\n")
    print(text)
    return text


if __name__ == "__main__":
    main()
