"""A deployed student's box trials in the batched env: the in-env side of the sim-to-sim comparison.

:class:`BoxTrialConfig` holds the settings both sides share (trials, seeds, the course,
the command, the reset noise, the fall limits); :func:`env_box_trials` runs them in
``ParkourEnv`` with the eager student, and :func:`trials_report` is the report both
sides give (:func:`~parkour_torchrl.deploy.mujoco_trial.run_sim2sim` for plain MuJoCo):
each :class:`~parkour_torchrl.eval.box_benchmark.TrialRecord` judged by
:func:`~parkour_torchrl.eval.box_benchmark.box_trial_outcome`, summed up by
:func:`~parkour_torchrl.eval.box_benchmark.summarize_trials`, with what a deployed
student adds (its yaw estimate's error, safety stops, the policy call's time).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from parkour_torchrl.envs import terminations as term_fns
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.box_benchmark import TrialRecord, box_trial_outcome, summarize_trials
from parkour_torchrl.robots import go2
from parkour_torchrl.terrain.course import BoxCourse, make_box_course

__all__ = ["BoxTrialConfig", "env_box_trials", "trials_report"]


def _check_number(name: str, value: Any, *, low: float, strict: bool) -> None:
    bad = isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
    if bad or (value <= low if strict else value < low):
        raise ConfigError(f"{name} must be a finite number {'>' if strict else '>='} {low:g}, got {value!r}")


@dataclass
class BoxTrialConfig:
    """The settings of box trials of a deployed student, in the env and in plain MuJoCo alike.

    Attributes:
        trials: trials, each with its own seed ``seed + i`` (joint noise and yaw).
        seed: the first trial's seed.
        seconds: a trial's time limit (s).
        box_height: the course's box (m; the paper's test: 0.32).
        command_vel: the forward-velocity command (m/s), fixed.
        reset_joint_noise: each joint starts at its default plus u[low, high] rad, clipped
            to its range (the env's reset, EP ``_reset_dofs``).
        spawn_yaw_range: initial yaw u[-r, r] (rad).
        safety_roll, safety_pitch: the fall limits (rad; default the env's termination
            limits; in plain MuJoCo the safety stop's).
    """

    trials: int = 10
    seed: int = 0
    seconds: float = go2.EPISODE_LENGTH_S
    box_height: float = 0.32
    command_vel: float = 0.5
    reset_joint_noise: tuple[float, float] = go2.RESET_JOINT_NOISE
    spawn_yaw_range: float = 0.1
    safety_roll: float = term_fns.MAX_ROLL
    safety_pitch: float = term_fns.MAX_PITCH

    def __post_init__(self) -> None:
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise ConfigError(f"trials must be an integer >= 1, got {self.trials!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("seconds", "box_height", "command_vel", "safety_roll", "safety_pitch"):
            _check_number(name, getattr(self, name), low=0, strict=True)
        _check_number("spawn_yaw_range", self.spawn_yaw_range, low=0, strict=False)
        try:
            low, high = (float(v) for v in self.reset_joint_noise)
        except (TypeError, ValueError):
            raise ConfigError(f"reset_joint_noise must be [low, high] in rad, got {self.reset_joint_noise!r}") from None
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ConfigError(f"reset_joint_noise must be finite with low <= high, got {self.reset_joint_noise!r}")
        self.reset_joint_noise = (low, high)

    @property
    def max_steps(self) -> int:
        return int(round(self.seconds / go2.POLICY_DT))


def trials_report(course: BoxCourse, records: Sequence[TrialRecord], seconds: float) -> dict[str, Any]:
    """The box figures of a deployed student's trials: :func:`summarize_trials` of the judged records, and more.

    Returns:
        :func:`~parkour_torchrl.eval.box_benchmark.summarize_trials`'s dict (here
        ``forward_distance`` is the base's furthest x past its spawn, m), plus
        ``safety_stops``, ``mean_yaw_error`` (rad, over every step of every trial),
        ``median_policy_ms`` / ``max_policy_ms`` (the policy call's wall-clock time;
        ``None`` for runs that do not time it) and ``per_trial`` (each judged trial with
        its ``forward_distance``, ``goals_reached``, ``final_base_pos`` and ``safety_stop``).
    """
    per_trial = []
    for r in records:
        outcome = box_trial_outcome(course, r, dt=go2.POLICY_DT, time_limit=seconds)
        per_trial.append({**outcome, "forward_distance": float(r.base_pos[:, 0].max() - r.spawn[0]),
                          "goals_reached": r.goals_reached,
                          "final_base_pos": [round(v, 3) for v in r.base_pos[-1].tolist()],
                          "safety_stop": r.safety_stop})
    timings = torch.tensor([t for r in records for t in r.policy_seconds], dtype=torch.float64) * 1e3
    return {
        **summarize_trials(per_trial),
        "safety_stops": sum(r.safety_stop is not None for r in records),
        "mean_yaw_error": float(torch.cat([r.yaw_error for r in records]).mean()),
        "median_policy_ms": float(timings.median()) if timings.numel() else None,
        "max_policy_ms": float(timings.max()) if timings.numel() else None,
        "per_trial": per_trial,
    }


def env_box_trials(student: torch.nn.Module, config: BoxTrialConfig, *, num_threads: int = 1,
                   torch_threads: int = 1) -> dict[str, Any]:
    """The box trials in the batched env: ``ParkourEnv`` on the box course, its ray-cast camera, the eager policy.

    One env per trial, all stepped together by :func:`~parkour_torchrl.eval.rollout.rollout`;
    the env's settings match the sim-to-sim run's: the nominal physics (no
    randomisation, no pushes), the fixed command, the camera at its nominal mount, the
    same reset joint noise and yaw range (other draws than the sim-to-sim seeds'), no
    observation noise, the deploy depth pipeline, the student in deploy mode (its yaw
    estimate as the heading everywhere). Each env's trace ends at its first
    termination or time-out.

    Args:
        student: a :class:`~parkour_torchrl.modules.student.StudentModel` (put in deploy mode here).
        config: the trials' settings.
        num_threads: the env's simulation threads.
        torch_threads: intra-op torch threads.

    Returns:
        :func:`trials_report`'s report, plus ``"initial_qpos"``: each trial's reset state.
    """
    from torchrl.envs import TransformedEnv

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.eval.rollout import rollout
    from parkour_torchrl.modules.student import student_env_transforms

    torch.set_num_threads(torch_threads)
    course = make_box_course(config.box_height)
    student = student.deploy()
    nominal = {"friction": (1.0, 1.0), "com_offset": (0.0, 0.0), "added_mass": (0.0, 0.0),
               "kp_strength": (1.0, 1.0), "kd_strength": (1.0, 1.0),
               "command_vel": (config.command_vel, config.command_vel), "push_interval_s": None}
    base = ParkourEnv(config.trials, terrain=course, randomization=nominal, curriculum=False,
                      episode_length_s=config.seconds, reset_joint_noise=config.reset_joint_noise,
                      spawn_yaw_range=config.spawn_yaw_range, depth_camera={"randomize": False},
                      num_threads=num_threads, seed=config.seed, max_roll=config.safety_roll,
                      # the heading fresh at every step, as the sim-to-sim yaw error reads it (the
                      # deployed student reads neither of the two refreshed inputs, heading and scandots)
                      max_pitch=config.safety_pitch, obs_refresh_steps=1, diagnostics=True)
    env = TransformedEnv(base, student_env_transforms(student, noise=False, depth_mode="deploy"))
    n = config.trials
    traces: dict[str, list] = {"base": [], "feet": [], "contact": [], "yaw_error": []}
    length = torch.full((n,), config.max_steps, dtype=torch.long)
    fell = torch.zeros(n, dtype=torch.bool)
    goals = torch.zeros(n, dtype=torch.long)

    def record(step) -> None:
        nonlocal goals
        nxt, d = step.td["next"], step.diagnostics
        traces["base"].append(d["base_pos"].float())
        traces["feet"].append(d["foot_pos"].float())
        traces["contact"].append(nxt["proprio", "foot_contact"] > 0)  # what the policy observed
        traces["yaw_error"].append((step.td["yaw_estimate"][:, 0] - nxt["heading"][:, 0]).abs())
        first_end = nxt["done"][:, 0] & step.active
        goals = torch.where(step.active, d["goal_index"][:, 0], goals)
        fell.logical_or_(first_end & nxt["terminated"][:, 0])
        length[first_end] = step.step

    td = env.reset()
    initial_qpos = td["diagnostics", "qpos"].clone()
    spawn = td["diagnostics", "base_pos"].float() - torch.tensor([0, 0, go2.SPAWN_HEIGHT])
    with torch.no_grad():
        rollout(env, student.policy, td, config.max_steps, observers=[record])
    records = []
    for k in range(n):
        t = int(length[k])
        records.append(TrialRecord(
            base_pos=torch.stack([b[k] for b in traces["base"][:t]]),
            foot_pos=torch.stack([f[k] for f in traces["feet"][:t]]),
            foot_contact=torch.stack([c[k] for c in traces["contact"][:t]]),
            yaw_error=torch.stack([e[k] for e in traces["yaw_error"][:t]]),
            fell=bool(fell[k]), final_goal_reached=int(goals[k]) >= course.goals.shape[2],
            goals_reached=int(goals[k]), spawn=spawn[k]))
    report = trials_report(course, records, config.seconds)
    report["initial_qpos"] = initial_qpos.tolist()  # each trial's start, for paired sim-to-sim trials
    return report
