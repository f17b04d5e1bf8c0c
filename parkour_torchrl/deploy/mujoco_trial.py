"""A sim-to-sim box trial: an exported student on one Go2 in plain MuJoCo, as it would run on the robot.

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

Each trial is a :class:`~parkour_torchrl.eval.box_benchmark.TrialRecord`, reported by
:func:`~parkour_torchrl.eval.box_trials.trials_report` as the in-env trials of
:func:`~parkour_torchrl.eval.box_trials.env_box_trials` are. The command line is
:mod:`parkour_torchrl.deploy.sim2sim`.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch

from parkour_torchrl.deploy.depth import DeployDepth, DepthFrameSchedule
from parkour_torchrl.deploy.observations import DeployObservations
from parkour_torchrl.envs import terminations as term_fns
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.box_benchmark import TrialRecord
from parkour_torchrl.eval.box_trials import BoxTrialConfig, trials_report
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices, go2_spec
from parkour_torchrl.sensors.depth_camera import DepthCameraConfig, mount_rotation
from parkour_torchrl.sim.ops import yaw_to_quat
from parkour_torchrl.terrain.course import BoxCourse, make_box_course

__all__ = [
    "DEPTH_CAMERA_NAME",
    "DepthRenderer",
    "Sim2SimConfig",
    "deploy_scene",
    "run_sim2sim",
    "run_trial",
]

DEPTH_CAMERA_NAME = "deploy_depth"
# A geom group the renderer leaves out: the robot's own geoms (the env's camera
# excludes the robot's tree from its rays). Groups are visual only, no physics.
_HIDDEN_GROUP = 5
# Our camera frame (x forward, y left, z up) to MuJoCo's (x right, y up, looking down -z):
# the columns are MuJoCo's axes in ours.
_OURS_FROM_MUJOCO_CAMERA = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class Sim2SimConfig(BoxTrialConfig):
    """The settings of a sim-to-sim run: :class:`~parkour_torchrl.eval.box_trials.BoxTrialConfig`'s (shared with the in-env run it is compared with), and the deployment's own.

    Attributes:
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

    Examples:
        >>> Sim2SimConfig(trials=2, seconds=0.5).max_steps
        25
    """

    hold_seconds: float = 1.0
    torque_limited_targets: bool = True
    torch_threads: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.torch_threads, bool) or not isinstance(self.torch_threads, int) or self.torch_threads < 1:
            raise ConfigError(f"torch_threads must be an integer >= 1, got {self.torch_threads!r}")
        if not isinstance(self.torque_limited_targets, bool):
            raise ConfigError(f"torque_limited_targets must be true or false, got {self.torque_limited_targets!r}")
        value = self.hold_seconds
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"hold_seconds must be a finite number >= 0, got {value!r}")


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
        goals_reached=observations.goals_passed, spawn=spawn.float(), safety_stop=stop, recorded_inputs=recorded,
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


def run_sim2sim(policy: Callable[..., Sequence[torch.Tensor]], config: Sim2SimConfig, *, hidden_size: int = 512,
                initial_qpos: Sequence[Sequence[float]] | None = None, progress: bool = False) -> dict[str, Any]:
    """``config.trials`` box trials of ``policy`` in plain MuJoCo, reported by :func:`~parkour_torchrl.eval.box_trials.trials_report`.

    With ``initial_qpos`` (one per trial, e.g.
    :func:`~parkour_torchrl.eval.box_trials.env_box_trials`'s ``"initial_qpos"``)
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
    return trials_report(course, records, config.seconds)
