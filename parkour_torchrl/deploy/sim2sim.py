"""Sim-to-sim on the command line: an exported student's box trials in plain MuJoCo, paired with the env's.

    MUJOCO_GL=egl python -m parkour_torchrl.deploy.sim2sim artifact=/path/student.pt
    MUJOCO_GL=egl python -m parkour_torchrl.deploy.sim2sim artifact=<a> trials=20 checkpoint=<its checkpoint>

The trials run in plain MuJoCo, as on the robot (:mod:`parkour_torchrl.deploy.mujoco_trial`:
the scene, the OpenGL depth, the deploy observations, the safety stop). With
``checkpoint=`` the same trials run first in the batched env with the eager student
(:func:`~parkour_torchrl.eval.box_trials.env_box_trials`: the env's ray-cast camera,
identical settings), and each sim-to-sim trial starts from its env trial's reset state,
so that the two can be compared: a large gap means the simulation and the deployment
code disagree somewhere. Both are judged by
:func:`~parkour_torchrl.eval.box_benchmark.box_trial_outcome` and reported side by side.

Bad input (an unknown option, a value out of range, a missing artifact, a ``checkpoint=``
whose student is not the artifact's policy, an ``out=`` that cannot be written, both
checked before the run) is one line on stderr and exit status 2.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from parkour_torchrl.deploy.mujoco_trial import Sim2SimConfig, run_sim2sim
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.box_trials import env_box_trials

__all__ = [
    "check_artifact_source",
    "main",
    "paired_summary",
    "parse_options",
    "report_table",
]

_OPTIONS: dict[str, str] = {
    "artifact": "an exported student artifact (.pt, .pt2 or .onnx of recipes/export.py)",
    "checkpoint": "the student checkpoint the artifact came from, to run the in-env comparison, paired (optional)",
    "out": "where to write the JSON report (optional)",
    **{f.name: f"Sim2SimConfig.{f.name}" for f in dataclasses.fields(Sim2SimConfig)},
}


def parse_options(argv: Sequence[str]) -> tuple[dict[str, str | None], Sim2SimConfig]:
    """``key=value`` arguments into the file options and a :class:`Sim2SimConfig`.

    Raises:
        ConfigError: an argument that is no ``key=value``, an unknown key (naming the
            allowed ones), a value of the wrong type or range, or no ``artifact``.

    Examples:
        >>> files, config = parse_options(["artifact=a.pt", "trials=3", "reset_joint_noise=[0,0.5]"])
        >>> files["artifact"], config.trials, config.reset_joint_noise
        ('a.pt', 3, (0.0, 0.5))
        >>> parse_options(["artifact=a.pt", "trails=3"])
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: unknown option 'trails'; allowed: artifact, checkpoint, out, trials, seed, seconds, box_height, command_vel, reset_joint_noise, spawn_yaw_range, safety_roll, safety_pitch, hold_seconds, torque_limited_targets, torch_threads
    """
    import yaml

    files: dict[str, str | None] = {"artifact": None, "checkpoint": None, "out": None}
    values: dict[str, Any] = {}
    for argument in argv:
        key, sep, raw = argument.partition("=")
        if not sep or not key:
            raise ConfigError(f"arguments are key=value, got {argument!r}; keys: {', '.join(_OPTIONS)}")
        if key not in _OPTIONS:
            raise ConfigError(f"unknown option {key!r}; allowed: {', '.join(_OPTIONS)}")
        if key in files:
            files[key] = raw
            continue
        try:
            values[key] = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError(f"{key} must be a number or a list, got {raw!r}") from None
    if not files["artifact"]:
        raise ConfigError("artifact must be given: artifact=<an exported student, .pt/.pt2/.onnx of recipes/export.py>")
    return files, Sim2SimConfig(**values)


_TABLE_ROWS = (("success rate (95% interval)", None), ("all four feet on top", "reached_top_fraction"),
               ("falls", "fall_fraction"), ("time (s)", "mean_time"), ("forward distance (m)", "forward_distance"),
               ("goals passed (of 8)", "goals_reached"), ("scrambling time (s)", "scrambling_time"),
               ("|yaw estimate - true delta yaw| (rad)", "mean_yaw_error"), ("safety stops", "safety_stops"),
               ("policy call, median (max) ms", "median_policy_ms"))


def report_table(columns: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`~parkour_torchrl.eval.box_trials.trials_report` reports side by side (one column each)."""
    names = list(columns)
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for label, key in _TABLE_ROWS:
        cells = []
        for name in names:
            r = columns[name]
            if key is None:
                low, high = r["interval"]
                cells.append(f"{r['success_rate']:.2f} ({low:.2f}-{high:.2f})")
            elif key == "median_policy_ms":
                cells.append("-" if r[key] is None else f"{r[key]:.1f} ({r['max_policy_ms']:.1f})")
            else:
                value = r[key]
                cells.append("-" if value is None else f"{value:.2f}" if isinstance(value, float) else str(value))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_summary(env: Mapping[str, Any], sim: Mapping[str, Any]) -> str:
    """One line comparing paired trials (the same start): how many end alike, and how far apart."""
    pairs = list(zip(env["per_trial"], sim["per_trial"]))
    same = sum(a["fell"] == b["fell"] and a["reached_top"] == b["reached_top"] and a["success"] == b["success"]
               for a, b in pairs)
    time_gap = sorted(abs(a["time"] - b["time"]) for a, b in pairs)
    distance_gap = sorted(abs(a["forward_distance"] - b["forward_distance"]) for a, b in pairs)
    return (f"paired trials (each from its env trial's start): the same outcome (fell, on top, success) in {same} of "
            f"{len(pairs)}; |time difference| median {time_gap[len(pairs) // 2]:.2f} s, max {time_gap[-1]:.2f} s; "
            f"|forward distance difference| median {distance_gap[len(pairs) // 2]:.2f} m, max {distance_gap[-1]:.2f} m")


def _writable_out(value: str) -> Path:
    out = Path(value)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"out={value}: its folder cannot be made ({error.strerror or error})") from None
    if out.is_dir() or not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ConfigError(f"out={value} cannot be written (a folder, or no write permission); pick another file")
    return out


def check_artifact_source(artifact: Any, student: torch.nn.Module, checkpoint: str | Path,
                          tolerance: float = 1e-3) -> None:
    """Refuses a ``checkpoint=`` whose student is not the policy ``artifact`` was exported from.

    The artifact and the checkpoint's eager student must give the same outputs (within
    ``tolerance``, the export's round-trip check) on the same inputs: another run, another
    iteration or another actor would make the paired comparison one of two different policies.

    Raises:
        ConfigError: naming the checkpoint, the artifact and the source its metadata names.
    """
    from parkour_torchrl.deploy.export import round_trip_error
    from parkour_torchrl.deploy.policy import StudentDeployPolicy

    eager = StudentDeployPolicy(student.deploy()).eval()
    try:
        error = round_trip_error(eager, artifact, [eager.example_inputs(2)])
        why = f"their outputs differ by {error:.3g} on the same inputs"
    except (RuntimeError, ValueError) as failure:  # another GRU size or input layout
        error, why = math.inf, f"its inputs do not fit the artifact's ({str(failure).splitlines()[0][:120]})"
    if not error <= tolerance:
        meta = artifact.metadata
        source = f"{meta.get('checkpoint', '?')} (actor {meta.get('actor', '?')}, iteration {meta.get('iteration', '?')})"
        raise ConfigError(f"checkpoint={checkpoint} is not the policy artifact={artifact.path} was exported from "
                          f"({why}); its metadata names {source}: pass that checkpoint, or none")


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (the module docstring); returns the exit status."""
    from parkour_torchrl.deploy.export import load_artifact
    from parkour_torchrl.utils.recipe_main import exit_on_config_error

    argv = sys.argv[1:] if argv is None else list(argv)
    with exit_on_config_error("sim2sim"):
        files, config = parse_options(argv)
        artifact = load_artifact(files["artifact"])
        if artifact.kind != "student":
            raise ConfigError(f"artifact={files['artifact']} is a {artifact.kind} artifact; sim2sim runs a student "
                              "(a robot has none of the teacher's privileged inputs)")
        out = _writable_out(files["out"]) if files["out"] else None  # before the run, not after it
        student = None
        if files["checkpoint"]:
            from parkour_torchrl.modules.student import StudentModel

            if not Path(files["checkpoint"]).is_file():
                raise ConfigError(f"checkpoint={files['checkpoint']}: no such file")
            student = StudentModel.from_checkpoint(files["checkpoint"])
            check_artifact_source(artifact, student, files["checkpoint"])  # else the pairing compares two policies
        hidden = int(artifact.metadata["inputs"][3]["shape"][-1])
        columns: dict[str, dict[str, Any]] = {}
        starts = None
        if student is not None:  # first, so that each sim-to-sim trial starts from its env trial's state
            columns["in-env (eager)"] = env_box_trials(student, config, torch_threads=config.torch_threads)
            starts = columns["in-env (eager)"]["initial_qpos"]
        columns[f"sim2sim ({artifact.format})"] = run_sim2sim(artifact, config, hidden_size=hidden,
                                                              initial_qpos=starts, progress=True)
    print(f"box benchmark, {config.box_height:g} m box, {config.trials} trials of up to {config.seconds:g} s, "
          f"command {config.command_vel:g} m/s\n")
    print(report_table(columns))
    if student is not None:
        print("\n" + paired_summary(columns["in-env (eager)"], columns[f"sim2sim ({artifact.format})"]))
    if out is not None:
        out.write_text(json.dumps({"artifact": str(artifact.path), "config": dataclasses.asdict(config),
                                   "results": columns}, indent=2))
        print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
