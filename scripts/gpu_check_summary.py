"""The figures of a ``scripts/gpu_check.sh`` folder against issue 13's targets, as Markdown.

    python scripts/gpu_check_summary.py <out_dir>            # prints, and writes <out_dir>/summary.md
    python scripts/gpu_check_summary.py --check-limits <dir> # the device's limits on what comes back

Reads what the check left there: ``steps.tsv`` (each step's status, seconds and limit),
``stage.log`` (call 1: the install and the CUDA-only tests), ``smoke.json``,
``system.json``, Warp's module lines in the steps' logs (``Module ... took N ms
(compiled)``: the compile time per kernel module, to size the next run),
``env_benchmark*.json`` (env and bare-physics steps/s), ``inference.log`` (paper
Table I timings), the training run's CSV scalars under ``teacher/``, and the
evaluation's ``eval/locomotion.json`` and ``eval/evaluation.json`` (the box benchmark).
A missing part is reported as not measured, never filled in. Only the training section
imports the project (its CSV reader): the rest is the standard library, so that a
summary is written even where the install failed.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path
from typing import Any

# issue 13, on one H100
TARGET_ENV_STEPS_4096 = 200_000
TARGET_TRAIN_STEPS = 100_000
TARGET_RATIO = 0.8


# the device tool: what comes back from $OUT
MAX_FILES, MAX_FILE_MIB, MAX_TOTAL_MIB, MAX_FOLDERS = 8, 16, 64, 2
_NAME = re.compile(r"^[A-Za-z0-9._-]+$")
_MODULE_LINE = re.compile(r"Module (\S+)(?: [0-9a-f]{7})? load on device '([^']+)' took ([0-9.]+) ms\s*(?:\((\w+)\))?")


def _load(path: Path) -> Any:
    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except ValueError:  # a step killed while writing
        return None


def steps_section(out: Path) -> list[str]:
    lines = ["## Steps", ""]
    path = out / "steps.tsv"
    if not path.is_file():
        return lines + ["no steps.tsv: the check did not start", ""]
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]
    lines += ["| step | status | seconds | limit (s) |", "|---|---|---:|---:|"]
    lines += [f"| {' | '.join(row)} |" for row in rows]
    stage = out / "stage.log"
    if stage.is_file():
        text = stage.read_text()
        status = re.search(r"cuda_only_tests status (\d+)", text)
        summary = [line for line in text.splitlines() if re.search(r"\d+ (passed|failed|skipped|error)", line)]
        lines += ["", f"- call 1 (install, CUDA-only tests): "
                  + ("not run to the end" if status is None else f"pytest status {status.group(1)}")
                  + (f" ({summary[-1].strip()})" if summary else "")]
    return lines + [""]


def smoke_section(out: Path) -> list[str]:
    lines = ["## Smoke (imports, warp.init, paper-grid env with and without the graph, a depth render)", ""]
    smoke = _load(out / "smoke.json")
    if not smoke:
        return lines + ["not measured", ""]
    for part in ("warp", "paper_grid", "depth"):
        result = smoke.get(part)
        if result is None:
            lines.append(f"- {part}: not reached")
        elif not result.get("ok"):
            lines.append(f"- {part}: FAILED, {result.get('error')}")
        elif part == "paper_grid":
            graph, eager = result["graph"], result["eager"]
            lines.append(f"- paper_grid: with the graph {graph['seconds']:.2f} s (graph used: {graph['uses_graph']}), "
                         f"without {eager['seconds']:.2f} s; diverged {graph['diverged']}/{eager['diverged']}; "
                         f"overflows {graph['overflows']}; max |qpos difference| {result['max_qpos_difference']:.2e}")
        else:
            shown = {k: v for k, v in result.items() if k not in ("ok", "traceback")}
            lines.append(f"- {part}: {shown}")
    return lines + [""]


def compile_section(out: Path) -> list[str]:
    lines = ["## Warp kernel modules (compile or load time, to size the next run)", ""]
    modules: dict[str, dict[str, float]] = {}
    per_step: dict[str, float] = {}
    for log in sorted(out.glob("*.log")):
        for name, _device, ms, how in _MODULE_LINE.findall(log.read_text(errors="replace")):
            entry = modules.setdefault(name, {"compiled_ms": 0.0, "loads": 0, "compiles": 0})
            entry["loads"] += 1
            if how == "compiled":
                entry["compiles"] += 1
                entry["compiled_ms"] += float(ms)
                per_step[log.stem] = per_step.get(log.stem, 0.0) + float(ms) / 1000
    if not modules:
        return lines + ["no module lines logged", ""]
    total = sum(m["compiled_ms"] for m in modules.values()) / 1000
    lines += [f"- {len(modules)} modules, {sum(m['compiles'] for m in modules.values())} compiles, "
              f"{total:.1f} s compiling in all; per step: "
              + ", ".join(f"{k} {v:.1f} s" for k, v in per_step.items()), "",
              "| module | compiles | compile time (s) | loads |", "|---|---:|---:|---:|"]
    slowest = sorted(modules.items(), key=lambda kv: -kv[1]["compiled_ms"])[:15]
    lines += [f"| {name} | {m['compiles']} | {m['compiled_ms'] / 1000:.1f} | {m['loads']} |" for name, m in slowest]
    return lines + [""]


def check_limits(root: Path) -> list[str]:
    """What under ``root`` (the device's $OUT) the device tool would not bring back."""
    problems, files, total = [], [], 0
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if any(not _NAME.match(part) for part in rel.parts):
            problems.append(f"{rel}: a name outside letters, digits, '.', '_' and '-'")
        if path.is_symlink() or not (path.is_file() or path.is_dir()):
            problems.append(f"{rel}: not a plain file or folder")
        elif path.is_file():
            files.append(rel)
            size = path.stat().st_size
            total += size
            if len(rel.parts) - 1 > MAX_FOLDERS:
                problems.append(f"{rel}: more than {MAX_FOLDERS} folders down")
            if size > MAX_FILE_MIB * 2**20:
                problems.append(f"{rel}: {size / 2**20:.1f} MiB, over {MAX_FILE_MIB} MiB")
    if len(files) > MAX_FILES:
        problems.append(f"{len(files)} files, over {MAX_FILES}: {[str(f) for f in files]}")
    if total > MAX_TOTAL_MIB * 2**20:
        problems.append(f"{total / 2**20:.1f} MiB in all, over {MAX_TOTAL_MIB} MiB")
    return problems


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
    try:
        from parkour_torchrl.eval.curves import read_scalars

        data = read_scalars(scalars[0])
    except Exception as error:  # the project or its CSV did not load: say so, keep the rest
        return lines + [f"the CSV logs could not be read ({type(error).__name__}: {error})", ""]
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
    lines += steps_section(out) + smoke_section(out) + compile_section(out) + env_section(out)
    inference = out / "inference.log"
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
    parser.add_argument("--check-limits", action="store_true",
                        help="check out_dir (the device's $OUT) against the limits on what comes back; exit 1 if over")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    if args.check_limits:
        problems = check_limits(out)
        print("\n".join(problems) if problems else f"{out}: within the device's limits on what comes back")
        if problems:
            sys.exit(1)
        return ""
    text = summarize(out)
    (out / "summary.md").write_text(text + "\n")
    print(text)
    return text


if __name__ == "__main__":
    main()
