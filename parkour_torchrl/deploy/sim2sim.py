"""Sim-to-sim: an exported student on one Go2 in plain MuJoCo, on the box course, as it would run on the robot.

    MUJOCO_GL=egl python -m parkour_torchrl.deploy.sim2sim artifact=/path/student.pt
    MUJOCO_GL=egl python -m parkour_torchrl.deploy.sim2sim artifact=<a> trials=20 checkpoint=<its checkpoint>

Nothing of the batched env runs here: the scene is one :class:`mujoco.MjModel` /
:class:`mujoco.MjData` (the env's Go2 and the course's geometry, built from the same
spec functions as :func:`parkour_torchrl.envs.compose_model`, plus a camera at the
nominal mount of :class:`~parkour_torchrl.sensors.DepthCameraConfig`), the depth comes
from MuJoCo's OpenGL :class:`mujoco.Renderer` (not the env's ray casts), the
observations are built from the raw ``MjData`` by :mod:`parkour_torchrl.deploy.observations`,
the depth by :mod:`parkour_torchrl.deploy.depth`, and the policy is the artifact (or
any callable with its signature) at 50 Hz: its joint targets are written to the PD
actuators and MuJoCo steps ``go2.DECIMATION`` substeps of ``go2.SIM_DT``, as the env
does. A **safety stop** ends a trial when roll or pitch passes its limit or a NaN shows
up (state or policy output): the targets go to the default pose, held for
``hold_seconds``, and the stop is reported.

Each trial is judged by :func:`parkour_torchrl.eval.box_benchmark.box_trial_outcome`,
the same function an in-env box evaluation uses; :func:`env_box_trials` runs that
in-env evaluation of the checkpoint the artifact came from (eager policy, the env's
ray-cast camera, identical settings), so that the two can be compared: a large gap
means the simulation and the deployment code disagree somewhere.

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
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

from parkour_torchrl.deploy.depth import DeployDepth, DepthFrameSchedule
from parkour_torchrl.deploy.observations import DeployObservations
from parkour_torchrl.envs import terminations as term_fns
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices, go2_spec
from parkour_torchrl.sensors.depth_camera import DepthCameraConfig, mount_rotation
from parkour_torchrl.sim.ops import yaw_to_quat
from parkour_torchrl.terrain.course import BoxCourse, make_box_course

__all__ = [
    "DEPTH_CAMERA_NAME",
    "DepthRenderer",
    "Sim2SimConfig",
    "TrialRecord",
    "deploy_scene",
    "env_box_trials",
    "main",
    "paired_summary",
    "parse_options",
    "run_sim2sim",
    "run_trial",
    "summarize_trials",
]

DEPTH_CAMERA_NAME = "deploy_depth"
# A geom group the renderer leaves out: the robot's own geoms (the env's camera
# excludes the robot's tree from its rays). Groups are visual only, no physics.
_HIDDEN_GROUP = 5
# Our camera frame (x forward, y left, z up) to MuJoCo's (x right, y up, looking down -z):
# the columns are MuJoCo's axes in ours.
_OURS_FROM_MUJOCO_CAMERA = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class Sim2SimConfig:
    """The settings of a sim-to-sim run (and of the in-env run it is compared with).

    Attributes:
        trials: trials, each with its own seed ``seed + i`` (joint noise and yaw).
        seed: the first trial's seed.
        seconds: a trial's time limit (s).
        box_height: the course's box (m; the paper's test: 0.32).
        command_vel: the forward-velocity command (m/s), fixed.
        reset_joint_noise: each joint starts at its default plus u[low, high] rad, clipped
            to its range (the env's reset, EP ``_reset_dofs``).
        spawn_yaw_range: initial yaw u[-r, r] (rad).
        safety_roll, safety_pitch: the safety stop's limits (rad; default the env's
            termination limits, so that a stop is what the env counts as a fall).
        hold_seconds: how long the safety stop holds the default pose (s).
        torque_limited_targets: send the artifact's ``joint_target`` (clipped at each
            policy step to the targets whose PD torque stays within the limits, as a
            robot's motor driver would receive them); ``False`` sends the env's own
            ``q_default + ACTION_SCALE * action``, whose torque MuJoCo's actuators clip
            at every substep. The two differ only while a torque saturates, as after a
            reset's joint noise (the CPU student of 2026-12-17, paired with the env from
            the same start: with ``False`` its actions equal the env's to 1e-6 for 45
            steps and to 1e-3 for 275; with ``True`` they differ by 1e-3 from the first
            step, and the base lies 0.12 m off the env's after 100 steps).
        torch_threads: intra-op torch threads.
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
    hold_seconds: float = 1.0
    torque_limited_targets: bool = True
    torch_threads: int = 1

    def __post_init__(self) -> None:
        for name in ("trials", "torch_threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("seconds", "box_height", "command_vel", "safety_roll", "safety_pitch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
        if not isinstance(self.torque_limited_targets, bool):
            raise ConfigError(f"torque_limited_targets must be true or false, got {self.torque_limited_targets!r}")
        for name in ("spawn_yaw_range", "hold_seconds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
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


def deploy_scene(course: BoxCourse, camera: DepthCameraConfig | None = None) -> mujoco.MjModel:
    """The env's model of ``course`` (the Go2 and the course's boxes) plus a depth camera on the base.

    The same two spec steps as :func:`parkour_torchrl.envs.compose_model` (a test
    checks the physics is the env's), then a camera named :data:`DEPTH_CAMERA_NAME`
    at ``camera``'s nominal mount (the centre of each randomised range: position
    ``pos_mean``, pitch 22.9 deg down, horizontal FOV 87 deg; MuJoCo's ``fovy`` is the
    vertical FOV of that pinhole). The robot's geoms are moved to a geom group the
    :class:`DepthRenderer` hides, and the clip planes put at 1 cm and past ``far``.

    Examples:
        >>> model = deploy_scene(make_box_course(0.32))
        >>> model.cam(DEPTH_CAMERA_NAME).fovy.round(2).tolist()
        [70.88]
    """
    camera = DepthCameraConfig(randomize=False) if camera is None else camera
    spec = go2_spec()
    course.add_to_spec(spec)
    angles = torch.tensor([sum(camera.roll_deg) / 2, sum(camera.pitch_deg) / 2, sum(camera.yaw_deg) / 2],
                          dtype=torch.float64).deg2rad()
    body_from_ours = mount_rotation(*angles[:, None])[0].numpy()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (body_from_ours @ _OURS_FROM_MUJOCO_CAMERA).reshape(-1))
    horizontal = math.radians(sum(camera.horizontal_fov_deg) / 2)
    fovy = math.degrees(2 * math.atan(math.tan(horizontal / 2) * camera.height / camera.width))
    spec.body(camera.body).add_camera(name=DEPTH_CAMERA_NAME, pos=list(camera.pos_mean), quat=quat.tolist(), fovy=fovy)
    model = spec.compile()
    robot = set(Go2Indices.from_model(model).robot_bodies.tolist())
    for geom in range(model.ngeom):
        if int(model.geom_bodyid[geom]) in robot:
            model.geom_group[geom] = _HIDDEN_GROUP
    extent = float(model.stat.extent)
    model.vis.map.znear = 0.01 / extent
    model.vis.map.zfar = 4.0 * camera.far / extent
    return model


class DepthRenderer:
    """z-depth images (H, W) in metres from the scene's depth camera, by MuJoCo's OpenGL renderer.

    The env's convention: the distance along the optical axis, ``far`` where nothing
    is within ``far``; the robot itself is not seen. Needs an OpenGL context
    (``MUJOCO_GL=egl`` on a headless machine).

    Args:
        model: a :func:`deploy_scene` model.
        camera: its camera config (image size and ``far``).
    """

    def __init__(self, model: mujoco.MjModel, camera: DepthCameraConfig | None = None) -> None:
        self.camera = DepthCameraConfig(randomize=False) if camera is None else camera
        try:
            self.renderer = mujoco.Renderer(model, height=self.camera.height, width=self.camera.width)
        except mujoco.FatalError as error:  # no display and no headless GL chosen
            raise ConfigError(f"MuJoCo's Renderer found no OpenGL context (MUJOCO_GL="
                              f"{os.environ.get('MUJOCO_GL', '<unset>')}): on a machine without a display run "
                              f"with MUJOCO_GL=egl ({str(error)[:80]})") from None
        self.renderer.enable_depth_rendering()
        self.model = model
        self.option = mujoco.MjvOption()
        self.option.geomgroup[_HIDDEN_GROUP] = 0

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        # mj_step leaves the kinematics (body and camera poses) a substep behind qpos: it
        # computes them before integrating. The env's ray casts place the camera from qpos
        # itself, so do the same here (a 5 ms stale camera moved ~40% of the trained
        # student's processed pixels by more than 1e-3). The next mj_step recomputes them.
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)
        self.renderer.update_scene(data, camera=DEPTH_CAMERA_NAME, scene_option=self.option)
        depth = self.renderer.render().astype(np.float32)  # linear z-depth, row 0 at the top
        far = self.camera.far
        return np.where(np.isfinite(depth) & (depth <= far), depth, np.float32(far))

    def close(self) -> None:
        self.renderer.close()


@dataclass
class TrialRecord:
    """One trial's trace (one row per policy step) and how it ended.

    Attributes:
        base_pos: (T, 3); foot_pos: (T, 4, 3); foot_contact: (T, 4) bool (the filtered
            contact the policy observes); yaw_error: (T,) |estimated - true delta yaw
            to the current goal| (rad).
        fell: ended by a fall (a safety stop, or the base below the ground).
        final_goal_reached: every goal passed.
        goals_passed: how many goals were passed.
        safety_stop: ``{"step", "time", "reason"}`` when the safety stop fired, and
            ``"held_upright"``: roll and pitch back within limits after the hold.
        recorded_inputs: the policy's input tuples of the first steps (when asked).
        policy_seconds: wall-clock time of each policy call (s).
    """

    base_pos: torch.Tensor
    foot_pos: torch.Tensor
    foot_contact: torch.Tensor
    yaw_error: torch.Tensor
    fell: bool
    final_goal_reached: bool
    goals_passed: int
    spawn: torch.Tensor
    safety_stop: dict[str, Any] | None = None
    recorded_inputs: list[tuple[torch.Tensor, ...]] = field(default_factory=list)
    policy_seconds: list[float] = field(default_factory=list)


def _place(model: mujoco.MjModel, data: mujoco.MjData, indices: Go2Indices, spawn: torch.Tensor, yaw: float,
           joints: np.ndarray) -> None:
    mujoco.mj_resetData(model, data)
    data.qpos[indices.base_qpos : indices.base_qpos + 3] = spawn.numpy() + np.array([0.0, 0.0, go2.SPAWN_HEIGHT])
    data.qpos[indices.base_qpos + 3 : indices.base_qpos + 7] = yaw_to_quat(torch.tensor(yaw, dtype=torch.float64)).numpy()
    data.qpos[list(indices.joint_qpos)] = joints
    data.ctrl[list(indices.actuators)] = go2.DEFAULT_JOINT_POS_VEC
    mujoco.mj_forward(model, data)


def _initial_joints(model: mujoco.MjModel, indices: Go2Indices, low: float, high: float,
                    rng: np.random.Generator) -> np.ndarray:
    default = np.array(go2.DEFAULT_JOINT_POS_VEC)
    joint_ids = [list(model.jnt_qposadr).index(int(a)) for a in indices.joint_qpos]
    limits = model.jnt_range[joint_ids]
    return np.clip(default + rng.uniform(low, high, size=default.shape), limits[:, 0], limits[:, 1])


def run_trial(
    policy: Callable[..., Sequence[torch.Tensor]],
    model: mujoco.MjModel,
    course: BoxCourse,
    renderer: Callable[[mujoco.MjData], np.ndarray],
    config: Sim2SimConfig,
    seed: int,
    *,
    hidden_size: int = 512,
    record_steps: int = 0,
    initial_qpos: np.ndarray | None = None,
) -> TrialRecord:
    """One box trial of ``policy`` in plain MuJoCo (the module docstring says what runs).

    Args:
        policy: ``(proprio (1, 48), history (1, 480), depth (1, 1, 58, 87), state (1, 1, H))
            -> (joint_target, action, yaw, state)``: a student artifact or its
            :class:`~parkour_torchrl.deploy.StudentDeployPolicy`.
        model: a :func:`deploy_scene` model of ``course``.
        course: the course (spawn point and goals).
        renderer: ``MjData -> (H, W)`` metric depth (a :class:`DepthRenderer`).
        config: the run's settings.
        seed: this trial's seed (joint noise, yaw).
        hidden_size: the policy's recurrent state width.
        record_steps: keep the policy's inputs of this many first steps.
        initial_qpos: start from this ``qpos`` (e.g. an env's reset state, for paired
            trials) instead of the one ``seed`` draws.
    """
    indices = Go2Indices.from_model(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    joints = _initial_joints(model, indices, *config.reset_joint_noise, rng)
    yaw = float(rng.uniform(-config.spawn_yaw_range, config.spawn_yaw_range))
    spawn = course.origins[0, 0].to(torch.float64).cpu()
    _place(model, data, indices, spawn, yaw, joints)
    if initial_qpos is not None:
        data.qpos[:] = initial_qpos
        mujoco.mj_forward(model, data)

    observations = DeployObservations(model, course.goals[0, 0], config.command_vel)
    depth = DeployDepth()
    schedule = DepthFrameSchedule(lambda: depth(renderer(data)), DepthCameraConfig().update_interval)
    proprio, history = observations.reset(data)
    image = schedule.reset()
    state = torch.zeros(1, 1, hidden_size)
    actuators = list(indices.actuators)
    default_pose = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
    trace: dict[str, list] = {"base": [], "feet": [], "contact": [], "yaw_error": []}
    fell = finished = False
    stop = None
    recorded: list[tuple[torch.Tensor, ...]] = []
    policy_seconds: list[float] = []
    for step in range(1, config.max_steps + 1):
        inputs = (proprio[None], history[None], image, state)
        if len(recorded) < record_steps:
            recorded.append(tuple(t.clone() for t in inputs))
        started = time.perf_counter()
        target, action, yaw_estimate, state = policy(*inputs)
        policy_seconds.append(time.perf_counter() - started)
        if not DeployObservations.finite(target, action, yaw_estimate, state):
            stop = {"step": step, "time": step * go2.POLICY_DT, "reason": "NaN in the policy's output"}
            break
        if not config.torque_limited_targets:
            target = default_pose + go2.ACTION_SCALE * action.double()
        data.ctrl[actuators] = target[0].double().numpy()
        mujoco.mj_step(model, data, nstep=go2.DECIMATION)
        proprio, history, finished = observations.step(data, action[0])
        image = schedule.step(step)
        s = observations.state
        trace["base"].append(s.base_pos[0].clone())
        trace["feet"].append(s.foot_pos[0].clone())
        trace["contact"].append(observations.contact[0].clone())
        true_heading = observations.heading()
        trace["yaw_error"].append(float((yaw_estimate[0, 0] - true_heading[0]).abs()))
        roll, pitch = float(s.roll[0]), float(s.pitch[0])
        if not (DeployObservations.finite(data.qpos, data.qvel, proprio) and math.isfinite(roll)):
            stop = {"step": step, "time": step * go2.POLICY_DT, "reason": "NaN in the robot's state"}
        elif abs(roll) > config.safety_roll:
            stop = {"step": step, "time": step * go2.POLICY_DT,
                    "reason": f"roll {roll:.2f} rad beyond {config.safety_roll:g}"}
        elif abs(pitch) > config.safety_pitch:
            stop = {"step": step, "time": step * go2.POLICY_DT,
                    "reason": f"pitch {pitch:.2f} rad beyond {config.safety_pitch:g}"}
        if stop is not None:
            break
        if float(s.base_pos[0, 2]) < float(spawn[2]) + term_fns.MIN_BASE_HEIGHT:  # the env's height cut-off
            fell = True
            break
        if finished:
            break
    if stop is not None:
        fell = True
        stop["held_upright"] = _hold_default_pose(model, data, indices, config)
    if not trace["base"]:  # stopped before the first step: the placed state is the trace
        s = observations.state
        trace = {"base": [s.base_pos[0]], "feet": [s.foot_pos[0]], "contact": [observations.contact[0]],
                 "yaw_error": [0.0]}
    return TrialRecord(
        base_pos=torch.stack(trace["base"]).float(), foot_pos=torch.stack(trace["feet"]).float(),
        foot_contact=torch.stack(trace["contact"]), yaw_error=torch.tensor(trace["yaw_error"]),
        fell=fell, final_goal_reached=observations.goals_passed >= course.goals.shape[2],
        goals_passed=observations.goals_passed, spawn=spawn.float(), safety_stop=stop, recorded_inputs=recorded,
        policy_seconds=policy_seconds)


def _hold_default_pose(model: mujoco.MjModel, data: mujoco.MjData, indices: Go2Indices, config: Sim2SimConfig) -> bool:
    # The safety stop: the default pose's targets, for hold_seconds; whether the robot
    # ends within the roll/pitch limits (on its feet) is reported.
    data.ctrl[list(indices.actuators)] = go2.DEFAULT_JOINT_POS_VEC
    if not np.isfinite(data.qpos).all():
        return False
    substeps = int(round(config.hold_seconds / go2.SIM_DT))
    if substeps:
        mujoco.mj_step(model, data, nstep=substeps)
    w, x, y, z = data.qpos[indices.base_qpos + 3 : indices.base_qpos + 7]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return bool(np.isfinite(data.qpos).all() and abs(roll) <= config.safety_roll and abs(pitch) <= config.safety_pitch)


def summarize_trials(course: BoxCourse, records: Sequence[TrialRecord], config: Sim2SimConfig) -> dict[str, Any]:
    """The box benchmark's figures over ``records`` (each judged by ``box_trial_outcome``).

    Returns a dict: ``trials``, ``success_rate`` with its 95% Wilson ``success_interval``,
    ``reached_top_rate``, ``fall_rate``, ``mean_scrambling_time`` (s, over the trials
    that reached the top; ``None`` if none did), ``mean_time`` (s), ``mean_forward_distance``
    (m: the base's furthest x past its spawn), ``mean_goals_passed``, ``safety_stops``,
    ``mean_yaw_error`` (rad), ``median_policy_ms`` / ``max_policy_ms`` (the policy call's
    wall-clock time; ``None`` for runs that do not time it) and ``per_trial``.
    """
    from parkour_torchrl.eval.box_benchmark import box_trial_outcome, success_interval

    outcomes = [box_trial_outcome(course, r.base_pos, r.foot_pos, r.foot_contact, fell=r.fell,
                                  final_goal_reached=r.final_goal_reached, dt=go2.POLICY_DT,
                                  time_limit=config.seconds) for r in records]
    n = len(outcomes)
    successes = sum(o.success for o in outcomes)
    scrambling = [o.scrambling_time for o in outcomes if o.scrambling_time is not None]
    forward = [float(r.base_pos[:, 0].max() - r.spawn[0]) for r in records]
    timings = torch.tensor([t for r in records for t in r.policy_seconds], dtype=torch.float64) * 1e3
    return {
        "trials": n,
        "success_rate": successes / n,
        "success_interval": list(success_interval(successes, n)),
        "reached_top_rate": sum(o.reached_top for o in outcomes) / n,
        "fall_rate": sum(o.fell for o in outcomes) / n,
        "mean_scrambling_time": (sum(scrambling) / len(scrambling)) if scrambling else None,
        "mean_time": sum(o.time for o in outcomes) / n,
        "mean_forward_distance": sum(forward) / n,
        "mean_goals_passed": sum(r.goals_passed for r in records) / n,
        "safety_stops": sum(r.safety_stop is not None for r in records),
        "mean_yaw_error": float(torch.cat([r.yaw_error for r in records]).mean()),
        "median_policy_ms": float(timings.median()) if timings.numel() else None,
        "max_policy_ms": float(timings.max()) if timings.numel() else None,
        "per_trial": [{**dataclasses.asdict(o), "forward_distance": f, "goals_passed": r.goals_passed,
                       "final_base_pos": [round(v, 3) for v in r.base_pos[-1].tolist()], "safety_stop": r.safety_stop}
                      for o, f, r in zip(outcomes, forward, records)],
    }


def run_sim2sim(policy: Callable[..., Sequence[torch.Tensor]], config: Sim2SimConfig, *, hidden_size: int = 512,
                initial_qpos: Sequence[Sequence[float]] | None = None, progress: bool = False) -> dict[str, Any]:
    """``config.trials`` box trials of ``policy`` in plain MuJoCo, summarised (:func:`summarize_trials`).

    With ``initial_qpos`` (one per trial, e.g. :func:`env_box_trials`'s ``"initial_qpos"``)
    each trial starts from that state: paired trials, the same start in both simulations.

    Examples:
        >>> from parkour_torchrl.deploy.policy import StudentDeployPolicy
        >>> from parkour_torchrl.modules.student import StudentModel
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> policy = StudentDeployPolicy(StudentModel(TeacherModel("mlp_small")).deploy())
        >>> report = run_sim2sim(policy, Sim2SimConfig(trials=1, seconds=0.2))  # doctest: +SKIP
        >>> report["trials"], report["mean_time"]  # doctest: +SKIP
        (1, 0.2)
    """
    torch.set_num_threads(config.torch_threads)
    course = make_box_course(config.box_height)
    model = deploy_scene(course)
    renderer = DepthRenderer(model)
    records = []
    try:
        for trial in range(config.trials):
            start = None if initial_qpos is None else np.asarray(initial_qpos[trial], dtype=np.float64)
            records.append(run_trial(policy, model, course, renderer, config, config.seed + trial,
                                     hidden_size=hidden_size, initial_qpos=start))
            if progress:
                print(f"  sim2sim trial {trial + 1}/{config.trials}: {records[-1].base_pos.shape[0]} steps",
                      file=sys.stderr)
    finally:
        renderer.close()
    return summarize_trials(course, records, config)


def env_box_trials(student: torch.nn.Module, config: Sim2SimConfig, *, num_threads: int = 1) -> dict[str, Any]:
    """The same box trials in the batched env: ``ParkourEnv`` on the box course, its ray-cast camera, the eager policy.

    One env per trial, all stepped together; the env's settings match the sim-to-sim
    run's: the nominal physics (no randomisation, no pushes), the fixed command, the
    camera at its nominal mount, the same reset joint noise and yaw range (other
    draws than the sim-to-sim seeds'), no observation noise, the deploy depth
    pipeline, the student in deploy mode (its yaw estimate as the heading
    everywhere). Each env's trace ends at its first termination or time-out.

    Args:
        student: a :class:`~parkour_torchrl.modules.student.StudentModel` (put in deploy mode here).
        config: the run's settings.
        num_threads: the env's simulation threads.

    Returns:
        :func:`summarize_trials`'s report, plus ``"initial_qpos"``: each trial's reset state.
    """
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import step_mdp

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.modules.student import student_env_transforms

    torch.set_num_threads(config.torch_threads)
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
                      max_pitch=config.safety_pitch, obs_refresh_steps=1)
    env = TransformedEnv(base, student_env_transforms(student, noise=False, depth_mode="deploy"))
    i = base.indices
    feet = torch.as_tensor(i.foot_geoms, dtype=torch.long)
    n = config.trials
    traces: dict[str, list] = {"base": [], "feet": [], "contact": [], "yaw_error": []}
    ended = torch.zeros(n, dtype=torch.bool)
    length = torch.full((n,), config.max_steps, dtype=torch.long)
    fell = torch.zeros(n, dtype=torch.bool)
    goals = torch.zeros(n, dtype=torch.long)
    td = env.reset()
    initial_qpos = base.sim.qpos.clone()
    spawn = initial_qpos[:, i.base_qpos : i.base_qpos + 3].float() - torch.tensor([0, 0, go2.SPAWN_HEIGHT])
    with torch.no_grad():
        for step in range(1, config.max_steps + 1):
            td = student.policy(td)
            yaw_estimate = td["yaw_estimate"][:, 0].clone()
            td = env.step(td)
            nxt = td["next"]
            traces["base"].append(base.sim.qpos[:, i.base_qpos : i.base_qpos + 3].clone().float())
            traces["feet"].append(base.sim.geom_xpos[:, feet].clone().float())
            traces["contact"].append(nxt["proprio", "foot_contact"] > 0)
            traces["yaw_error"].append((yaw_estimate - nxt["heading"][:, 0]).abs())
            done = nxt["done"][:, 0] & ~ended
            goals = torch.where(ended, goals, base.goal_index)
            fell |= done & nxt["terminated"][:, 0]
            length[done] = step
            ended |= done
            if bool(ended.all()):
                break
            td = step_mdp(td)
    records = []
    for k in range(n):
        t = int(length[k])
        records.append(TrialRecord(
            base_pos=torch.stack([b[k] for b in traces["base"][:t]]),
            foot_pos=torch.stack([f[k] for f in traces["feet"][:t]]),
            foot_contact=torch.stack([c[k] for c in traces["contact"][:t]]),
            yaw_error=torch.stack([e[k] for e in traces["yaw_error"][:t]]),
            fell=bool(fell[k]), final_goal_reached=int(goals[k]) >= course.goals.shape[2],
            goals_passed=int(goals[k]), spawn=spawn[k]))
    report = summarize_trials(course, records, config)
    report["initial_qpos"] = initial_qpos.tolist()  # each trial's start, for paired sim-to-sim trials
    return report


# ---------------------------------------------------------------------------- command line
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


_TABLE_ROWS = (("success rate (95% interval)", None), ("all four feet on top", "reached_top_rate"),
               ("falls", "fall_rate"), ("time (s)", "mean_time"), ("forward distance (m)", "mean_forward_distance"),
               ("goals passed (of 8)", "mean_goals_passed"), ("scrambling time (s)", "mean_scrambling_time"),
               ("|yaw estimate - true delta yaw| (rad)", "mean_yaw_error"), ("safety stops", "safety_stops"),
               ("policy call, median (max) ms", "median_policy_ms"))


def report_table(columns: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`summarize_trials` reports side by side (one column each)."""
    names = list(columns)
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for label, key in _TABLE_ROWS:
        cells = []
        for name in names:
            r = columns[name]
            if key is None:
                low, high = r["success_interval"]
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
    from parkour_torchrl.utils.runs import exit_on_config_error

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
            columns["in-env (eager)"] = env_box_trials(student, config)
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
