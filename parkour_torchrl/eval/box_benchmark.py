"""The box benchmark: the paper's real-world test of climbing onto a 32 cm box and down its far side.

The pure part, which needs no env and is what a sim-to-sim check of an exported policy
reuses: a :class:`TrialRecord` is one trial's trace (base and foot positions, foot
contacts, one row per policy step) and how it ended, :func:`box_trial_outcome` judges it,
:func:`summarize_trials` sums judged trials up, :func:`success_interval` puts a Wilson
score interval on a success count.

The batched part: :func:`box_env_kwargs` turns a training env's keyword arguments into
``trials`` envs on :func:`~parkour_torchrl.terrain.make_box_course` (the run's
randomisation kept), :func:`run_box_benchmark` runs one trial per env with deterministic
actions (deploy noise on unless ``noise=False``) and judges each;
:func:`box_table` and :func:`plot_box` report several policies side by side.

Geometry (world frame, from :attr:`~parkour_torchrl.terrain.course.BoxCourse.box_extent`
``(x_min, x_max, y_min, y_max, top_z)``; foot positions are the centres of the foot
spheres, radius :data:`~parkour_torchrl.robots.go2.FOOT_RADIUS`):

* **at the box**: the foot centre lies within :data:`FACE_MARGIN` of the box's footprint
  in x and y (a foot pressed against a face sits one foot radius outside it).
* **first contact with the box face**: the first step at which a foot in contact is at
  the box and higher than :data:`LIFT_MARGIN` above resting on the ground (centre above
  ``FOOT_RADIUS + LIFT_MARGIN``): it touches the face or the top, not the ground in front.
* **on top**: the foot centre lies over the footprint (no margin) and no lower than
  :data:`TOP_MARGIN` below resting on the top (``top_z + FOOT_RADIUS - TOP_MARGIN``); a
  swing foot above the top counts. **All four feet on top** is every foot on top at the
  same step.
* **down on the far side**: every foot centre and the base beyond ``x_max`` and every
  foot below the on-top height.
* **scrambling time**: from the first contact with the box face to the first step with
  all four feet on top. A trace whose contacts never show the box before that step
  (contact flags lost, or a hand-built trace) starts the clock at that step: 0 s.
* **success**: the trial did not fall, had all four feet on top, later came down on the
  far side and reached the final goal, all within ``time_limit``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from statistics import NormalDist
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs import EnvBase

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.figures import save_figure
from parkour_torchrl.robots import go2
from parkour_torchrl.terrain.course import BoxCourse, make_box_course

__all__ = [
    "BOX_TIME_LIMIT_S",
    "FACE_MARGIN",
    "LIFT_MARGIN",
    "TOP_MARGIN",
    "TrialRecord",
    "box_env_kwargs",
    "box_table",
    "box_trial_outcome",
    "plot_box",
    "run_box_benchmark",
    "success_interval",
    "summarize_trials",
]

#: A foot centre within this distance (m) of the box's footprint in x and y is at the box:
#: a foot on the face sits one foot radius (2.2 cm) out, plus slack for the contact
#: sensor seeing the touch a step late.
FACE_MARGIN: float = 0.05
#: A foot centre this far (m) above resting on the ground is off the ground.
LIFT_MARGIN: float = 0.02
#: A foot centre no more than this far (m) below resting on the box's top is on top
#: (feet sink a few mm into the contact; a foot over the box's edge tilts).
TOP_MARGIN: float = 0.02
#: The default time limit of a trial (s): the course runs 6.5 m from the spawn point to
#: the final goal, which the slowest command of the default randomisation (0.3 m/s)
#: covers in 21.7 s on flat ground, so EP's 20 s episode would fail a perfect policy.
BOX_TIME_LIMIT_S: float = 30.0


@dataclass
class TrialRecord:
    """One box trial: its trace (one row per policy step) and how it ended.

    The one record of a trial, whichever simulation ran it (the batched env, plain
    MuJoCo): :func:`box_trial_outcome` judges it.

    Attributes:
        base_pos: (T, 3) world position of the base after each policy step.
        foot_pos: (T, 4, 3) world position of each foot centre.
        foot_contact: (T, 4) bool, each foot in contact (the filtered contact the policy observes).
        fell: ended by a fall (the env's termination, a sim-to-sim safety stop or the base below the ground).
        final_goal_reached: every goal passed.
        goals_reached: how many goals were passed.
        spawn: (3,) the spawn point on the ground, where one is known.
        yaw_error: (T,) |estimated - true delta yaw to the current goal| (rad), for a
            policy that estimates it (the student).
        safety_stop: ``{"step", "time", "reason", "held_upright"}`` when a sim-to-sim
            safety stop fired (``held_upright``: roll and pitch back within limits after the hold).
        recorded_inputs: the policy's input tuples of the first steps (when asked).
        policy_seconds: wall-clock time of each policy call (s), where timed.
    """

    base_pos: Tensor
    foot_pos: Tensor
    foot_contact: Tensor
    fell: bool = False
    final_goal_reached: bool = False
    goals_reached: int = 0
    spawn: Tensor | None = None
    yaw_error: Tensor | None = None
    safety_stop: dict[str, Any] | None = None
    recorded_inputs: list[tuple[Tensor, ...]] = field(default_factory=list)
    policy_seconds: list[float] = field(default_factory=list)


def _first(mask: Tensor) -> int | None:
    hits = mask.nonzero()
    return int(hits[0, 0]) if hits.numel() else None


def box_trial_outcome(course: BoxCourse, trial: TrialRecord, *, dt: float, time_limit: float) -> dict[str, Any]:
    """Judges one box trial from its trace (the module docstring defines every term and margin).

    Args:
        course: the course the trial ran on (its ``box_extent``).
        trial: its trace and end (``fell``, ``final_goal_reached``: within ``time_limit``).
        dt: s per row of the trace (the policy step).
        time_limit: s a trial may run; the trace must not be longer.

    Returns:
        A JSON-ready dict: ``success`` (on top, then down on the far side at the final
        goal, no fall, within the time limit), ``fell``, ``scrambling_time`` (s from the
        first contact with the box face to all four feet on top; ``None`` if never all
        four on top), ``time`` (s the trial ran: policy steps x dt), ``reached_top``
        (all four feet on top at some step).

    Raises:
        ValueError: shapes that do not match, an empty trace, a trace longer than ``time_limit``.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.terrain import make_box_course
        >>> course = make_box_course(0.32)          # box x in [2.5, 3.5], y in [1.2, 2.8]
        >>> def feet_at(x, z):                      # four feet around (x, 2.0) at height z
        ...     return torch.tensor([[x + 0.2, 1.9, z], [x + 0.2, 2.1, z], [x - 0.2, 1.9, z], [x - 0.2, 2.1, z]])
        >>> stand, top = go2.FOOT_RADIUS, 0.32 + go2.FOOT_RADIUS
        >>> feet = torch.stack([feet_at(1.0, stand), feet_at(2.3, 0.15), feet_at(3.0, top), feet_at(4.5, stand)])
        >>> base = feet.mean(1) + torch.tensor([0.0, 0.0, 0.28])
        >>> contact = torch.ones(4, 4, dtype=torch.bool)
        >>> r = box_trial_outcome(course, TrialRecord(base, feet, contact, final_goal_reached=True), dt=0.5,
        ...                       time_limit=10.0)
        >>> r["success"], r["reached_top"], r["scrambling_time"], r["time"]
        (True, True, 0.5, 2.0)
        >>> box_trial_outcome(course, TrialRecord(base[:2], feet[:2], contact[:2], fell=True), dt=0.5,
        ...                   time_limit=10.0)["reached_top"]
        False
    """
    base_pos, foot_pos, foot_contact = trial.base_pos, trial.foot_pos, trial.foot_contact
    if base_pos.ndim != 2 or base_pos.shape[-1] != 3 or base_pos.shape[0] == 0:
        raise ValueError(f"base_pos must be (T, 3) with T >= 1, got {tuple(base_pos.shape)}")
    steps = base_pos.shape[0]
    if foot_pos.shape != (steps, 4, 3):
        raise ValueError(f"foot_pos must be ({steps}, 4, 3) like base_pos, got {tuple(foot_pos.shape)}")
    if foot_contact.shape != (steps, 4):
        raise ValueError(f"foot_contact must be ({steps}, 4) like base_pos, got {tuple(foot_contact.shape)}")
    if not (dt > 0 and math.isfinite(dt)) or not (time_limit > 0 and math.isfinite(time_limit)):
        raise ValueError(f"dt and time_limit must be finite and > 0, got {dt} and {time_limit}")
    duration = steps * dt
    if duration > time_limit + 0.5 * dt:
        raise ValueError(f"the trace holds {steps} steps ({duration:g} s), longer than time_limit {time_limit:g} s")
    x_min, x_max, y_min, y_max, top_z = course.box_extent
    feet = foot_pos.detach().double().cpu()
    fx, fy, fz = feet[..., 0], feet[..., 1], feet[..., 2]
    contact = foot_contact.detach().bool().cpu()

    at_box = ((fx >= x_min - FACE_MARGIN) & (fx <= x_max + FACE_MARGIN)
              & (fy >= y_min - FACE_MARGIN) & (fy <= y_max + FACE_MARGIN))
    lifted = fz > go2.FOOT_RADIUS + LIFT_MARGIN
    touch = (contact & at_box & lifted).any(-1)  # (T,)
    top_height = top_z + go2.FOOT_RADIUS - TOP_MARGIN
    on_top = (fx >= x_min) & (fx <= x_max) & (fy >= y_min) & (fy <= y_max) & (fz >= top_height)
    all_on_top = on_top.all(-1)
    down_far = (fx > x_max).all(-1) & (fz < top_height).all(-1) & (base_pos.detach().double().cpu()[:, 0] > x_max)

    topped = _first(all_on_top)
    scrambling_time = None
    dismounted = False
    if topped is not None:
        first_touch = _first(touch[: topped + 1])
        start = topped if first_touch is None else first_touch
        scrambling_time = (topped - start) * dt
        dismounted = bool(down_far[topped + 1 :].any())
    success = (not trial.fell) and topped is not None and dismounted and bool(trial.final_goal_reached)
    return {"success": success, "fell": bool(trial.fell), "scrambling_time": scrambling_time, "time": duration,
            "reached_top": topped is not None}


def success_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate (Wilson 1927), which stays in [0, 1] and is not empty at 0 or n of n.

    Args:
        successes: trials that succeeded, ``0 <= successes <= trials``.
        trials: trials run, ``>= 1``.
        confidence: the interval's coverage, in (0, 1).

    Returns:
        ``(low, high)``.

    Raises:
        ValueError: counts or confidence out of range.

    Examples:
        >>> low, high = success_interval(0, 20)
        >>> low, round(high, 3)
        (0.0, 0.161)
        >>> [round(v, 3) for v in success_interval(10, 20)]
        [0.299, 0.701]
    """
    for name, value in (("successes", successes), ("trials", trials)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need trials >= 1 and 0 <= successes <= trials, got {successes} of {trials}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    # exactly 0 (n of n: 1) at the ends, where the formula leaves float rounding
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def box_env_kwargs(env_kwargs: Mapping[str, Any], *, height: float = 0.32, trials: int = 20,
                   time_limit: float = BOX_TIME_LIMIT_S) -> dict[str, Any]:
    """``ParkourEnv`` keyword arguments for ``trials`` box trials, from a training env's (:func:`training_env_kwargs`).

    The terrain becomes :func:`~parkour_torchrl.terrain.make_box_course` of ``height``
    (every env on it), the episode lasts ``time_limit`` from step 0, and the curriculum is
    off; the randomisation (physics, commands, pushes, spawn jitter, reset joint noise)
    and everything else stay the run's, as at deployment.

    Raises:
        ConfigError: ``height``, ``trials`` or ``time_limit`` out of range.

    Examples:
        >>> kwargs = box_env_kwargs({"num_envs": 128, "terrain": {"num_rows": 4}, "episode_length_s": 10.0,
        ...                          "randomization": {"friction": [0.6, 2.0]}}, height=0.1, trials=4)
        >>> kwargs["num_envs"], kwargs["terrain"].box_height, kwargs["episode_length_s"], kwargs["randomization"]
        (4, 0.1, 30.0, {'friction': [0.6, 2.0]})
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError(f"trials must be an integer >= 1, got {trials!r}")
    for name, value in (("box_height", height), ("time_limit", time_limit)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    # a box lower than a foot off the ground could not be told from the ground by its margins
    if height <= go2.FOOT_RADIUS + LIFT_MARGIN:
        raise ConfigError(f"box_height must be above {go2.FOOT_RADIUS + LIFT_MARGIN:g} m (a foot off the ground), "
                          f"got {height!r}")
    kwargs = dict(env_kwargs)
    kwargs.update(num_envs=trials, terrain=make_box_course(float(height)), episode_length_s=float(time_limit),
                  random_initial_episode_length=False, curriculum=False)
    return kwargs


def run_box_benchmark(
    env: EnvBase | Callable[[], EnvBase],
    policy: Callable[[TensorDictBase], TensorDictBase],
    *,
    time_limit: float = BOX_TIME_LIMIT_S,
    seed: int = 0,
    noise: bool = True,
    progress: bool = False,
    desc: str = "box",
    observer: Callable | None = None,
) -> dict[str, Any]:
    """One box trial per env, deterministic actions, each judged by :func:`box_trial_outcome`.

    Runs :func:`~parkour_torchrl.eval.evaluate_locomotion` for ``time_limit`` (every
    env's first episode from a seeded reset, the policy's mode, the env's stochastic
    transforms on with ``noise``: the deployment's observation noise and contact flips),
    recording each env's base and foot positions and foot contacts up to the end of its
    trial (a fall, the last goal, the time limit). A trial reached the final goal when
    its episode ended by passing every goal.

    Args:
        env: a ParkourEnv on a :class:`~parkour_torchrl.terrain.course.BoxCourse` (or a
            ``TransformedEnv`` around one, or a factory of one: :func:`box_env_kwargs`).
        policy: writes ``"action"``.
        time_limit: s a trial may last.
        seed: seeds the env and, with ``noise``, the noise transforms.
        noise: keep the env's noise transforms on (deployment); ``False``: noise-free.
        progress: a tqdm bar over the policy steps.
        desc: the bar's label.
        observer: also shown every :class:`~parkour_torchrl.eval.rollout.EvalStep` (a video).

    Returns:
        A JSON-ready dict: ``box_height``, ``box_extent``, ``time_limit``, ``seed``,
        ``noise``, ``trials`` (one :func:`box_trial_outcome` each, with its
        ``forward_distance``, ``goals_reached``, ``past_box``: the base ended beyond the
        box's far edge, and ``around_box``: the base was beside the box, outside its y
        span, while level with it in x) and :func:`summarize_trials` of them.

    Raises:
        ConfigError: the env's terrain is not a box course.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.eval import zero_action_policy
        >>> kwargs = box_env_kwargs({"num_threads": 1}, trials=2)
        >>> result = run_box_benchmark(lambda: ParkourEnv(seed=0, **kwargs), zero_action_policy(), time_limit=0.5)
        >>> result["summary"]["successes"], result["summary"]["trials"], result["trials"][0]["reached_top"]
        (0, 2, False)
    """
    from parkour_torchrl.eval.locomotion import evaluate_locomotion
    from parkour_torchrl.terrain import NUM_GOALS

    from parkour_torchrl.eval.rollout import parkour_base_env

    traces: dict[str, list[Tensor]] = {"base": [], "feet": [], "contact": []}
    course: list[BoxCourse] = []

    def record(step) -> None:
        if not course:
            terrain = parkour_base_env(step.env).terrain
            if not isinstance(terrain, BoxCourse):
                raise ConfigError(f"the box benchmark needs an env on make_box_course(...); its terrain is a "
                                  f"{type(terrain).__name__}")
            course.append(terrain)
        # kept where the env's outputs live and read back once at the end: a copy per
        # step would wait for the GPU at every step
        d = step.diagnostics
        traces["base"].append(d["base_pos"])
        traces["feet"].append(d["foot_pos"])
        traces["contact"].append(d["foot_contact_filtered"])
        if observer is not None:
            observer(step)

    result = evaluate_locomotion(env, policy, seconds=time_limit, seed=seed, noise=noise, progress=progress,
                                 desc=desc, observer=record)
    box = course[0]
    base, feet, contact = (torch.stack(traces[k], 1).cpu() for k in ("base", "feet", "contact"))  # (n, T, ...)
    dt, per_env = result["dt"], result["per_env"]
    trials = []
    for i in range(result["num_envs"]):
        steps = max(1, round(per_env["time_survived"][i] / dt))
        record = TrialRecord(base[i, :steps], feet[i, :steps], contact[i, :steps], fell=per_env["fell"][i],
                             final_goal_reached=per_env["goals_reached"][i] >= NUM_GOALS,
                             goals_reached=per_env["goals_reached"][i])
        trials.append({**box_trial_outcome(box, record, dt=dt, time_limit=result["seconds"]),
                       "forward_distance": per_env["forward_distance"][i], "goals_reached": record.goals_reached,
                       **_route(box, record.base_pos)})
    return {"box_height": box.box_height, "box_extent": list(box.box_extent), "time_limit": result["seconds"],
            "seed": seed, "noise": noise, "dt": dt, "trials": trials, "summary": summarize_trials(trials)}


def _route(box: BoxCourse, base: Tensor) -> dict[str, bool]:
    # past_box: the base ended beyond the box's far edge (over it or around it);
    # around_box: the base was beside the box (outside its y span) while level with it in x
    x_min, x_max, y_min, y_max, _ = box.box_extent
    x, y = base[:, 0].double(), base[:, 1].double()
    level = (x >= x_min) & (x <= x_max)
    return {"past_box": bool(x[-1] > x_max), "around_box": bool((level & ((y < y_min) | (y > y_max))).any())}


def summarize_trials(trials: Sequence[Mapping[str, Any]], confidence: float = 0.95) -> dict[str, Any]:
    """The box benchmark's figures over judged trials: success rate with its Wilson interval, falls, on top, times.

    The one summary of box trials, in the env (:func:`run_box_benchmark`) or in plain
    MuJoCo (:func:`~parkour_torchrl.eval.box_trials.trials_report`). Where every trial
    has them, also the shares that ended past the box (``past_box_fraction``) and that
    went beside it (``around_box_fraction``), and the means of ``forward_distance``
    and ``goals_reached``.

    Args:
        trials: :func:`box_trial_outcome` dicts (``run_box_benchmark(...)["trials"]``).
        confidence: of the interval.

    Returns:
        ``trials``, ``successes``, ``success_rate``, ``confidence``, ``interval``,
        ``fall_fraction``, ``reached_top_fraction``, ``scrambling_time`` (the mean over
        the trials that got all four feet on top; ``None`` when none did), ``mean_time``,
        and those of the optional figures the trials hold.

    Examples:
        >>> t = [{"success": True, "fell": False, "reached_top": True, "scrambling_time": 1.5, "time": 8.0},
        ...      {"success": False, "fell": True, "reached_top": False, "scrambling_time": None, "time": 2.0}]
        >>> s = summarize_trials(t)
        >>> s["success_rate"], s["fall_fraction"], s["scrambling_time"], [round(v, 2) for v in s["interval"]]
        (0.5, 0.5, 1.5, [0.09, 0.91])
    """
    n = len(trials)
    if n == 0:
        raise ValueError("summarize_trials needs at least one trial")
    successes = sum(bool(t["success"]) for t in trials)
    scrambles = [t["scrambling_time"] for t in trials if t["scrambling_time"] is not None]
    out = {
        "trials": n, "successes": successes, "success_rate": successes / n, "confidence": confidence,
        "interval": list(success_interval(successes, n, confidence)),
        "fall_fraction": sum(bool(t["fell"]) for t in trials) / n,
        "reached_top_fraction": sum(bool(t["reached_top"]) for t in trials) / n,
        # over the trials that got all four feet on top; None when none did
        "scrambling_time": sum(scrambles) / len(scrambles) if scrambles else None,
        "mean_time": sum(t["time"] for t in trials) / n,
    }
    for name in ("past_box", "around_box"):  # run_box_benchmark's route figures
        if all(name in t for t in trials):
            out[f"{name}_fraction"] = sum(bool(t[name]) for t in trials) / n
    for name in ("forward_distance", "goals_reached"):
        if all(name in t for t in trials):
            out[name] = sum(t[name] for t in trials) / n
    return out


def box_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`run_box_benchmark` results, one row per policy.

    Examples:
        >>> t = [{"success": False, "fell": False, "reached_top": False, "scrambling_time": None, "time": 20.0}]
        >>> print(box_table({"zero actions": {"box_height": 0.32, "noise": True, "summary": summarize_trials(t)}}))
        | actions | box (m) | noise | trials | success | 95% interval | on top | falls | scrambling time (s) | past the box | beside it | forward (m) |
        |---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|
        | zero actions | 0.32 | on | 1 | 0% | 0-79% | 0% | 0% | - | - | - | - |
    """
    lines = ["| actions | box (m) | noise | trials | success | 95% interval | on top | falls | scrambling time (s) "
             "| past the box | beside it | forward (m) |",
             "|---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for label, result in results.items():
        m = result["summary"]
        low, high = m["interval"]
        scramble = "-" if m["scrambling_time"] is None else f"{m['scrambling_time']:.2f}"
        lines.append(f"| {label} | {result['box_height']:.2f} | {'on' if result['noise'] else 'off'} | {m['trials']} | "
                     f"{100 * m['success_rate']:.0f}% | {100 * low:.0f}-{100 * high:.0f}% | "
                     f"{100 * m['reached_top_fraction']:.0f}% | {100 * m['fall_fraction']:.0f}% | {scramble} | "
                     + (f"{100 * m['past_box_fraction']:.0f}% | {100 * m['around_box_fraction']:.0f}% | "
                        f"{m['forward_distance']:.2f} |" if "past_box_fraction" in m else "- | - | - |"))
    return "\n".join(lines)


def plot_box(results: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """Bar charts of :func:`run_box_benchmark` results: success rate with its interval, on top, falls.

    Returns:
        ``path``, a PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(results)
    summaries = [results[k]["summary"] for k in labels]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    positions = range(len(labels))
    rates = [100 * s["success_rate"] for s in summaries]
    errors = [[r - 100 * s["interval"][0] for r, s in zip(rates, summaries)],
              [100 * s["interval"][1] - r for r, s in zip(rates, summaries)]]
    axes[0].bar(positions, rates, yerr=errors, capsize=4, color="tab:green")
    axes[0].set_title(f"success ({int(100 * summaries[0]['confidence'])}% Wilson interval)")
    axes[1].bar(positions, [100 * s["reached_top_fraction"] for s in summaries], color="tab:blue")
    axes[1].set_title("all four feet on top")
    axes[2].bar(positions, [100 * s["fall_fraction"] for s in summaries], color="tab:red")
    axes[2].set_title("falls")
    for ax in axes:
        ax.set_xticks(list(positions), labels, rotation=20, ha="right")
        ax.set_ylim(0, 100)
        ax.set_ylabel("% of trials")
    height = next(iter(results.values()))["box_height"]
    fig.suptitle(f"box benchmark, {height:.2f} m box, {summaries[0]['trials']} trials")
    return save_figure(fig, path)
