import json
import math

import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from parkour_torchrl.deploy import StudentDeployPolicy, export_policy
from parkour_torchrl.deploy.mujoco_trial import DepthRenderer, Sim2SimConfig, deploy_scene, run_sim2sim, run_trial
from parkour_torchrl.deploy.sim2sim import main, parse_options
from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.eval.box_trials import env_box_trials
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.student import StudentModel, student_env_transforms
from parkour_torchrl.modules.teacher import TeacherModel
from parkour_torchrl.robots import go2
from parkour_torchrl.sim.ops import yaw_to_quat
from parkour_torchrl.terrain import make_box_course

NOMINAL = {"friction": (1.0, 1.0), "com_offset": (0.0, 0.0), "added_mass": (0.0, 0.0), "kp_strength": (1.0, 1.0),
           "kd_strength": (1.0, 1.0), "command_vel": (0.5, 0.5), "push_interval_s": None}


@pytest.fixture(scope="module")
def scene():
    course = make_box_course(0.32)
    model = deploy_scene(course)
    renderer = DepthRenderer(model)
    yield course, model, renderer
    renderer.close()


@pytest.fixture(scope="module")
def small_student():
    torch.manual_seed(0)
    return StudentModel.from_teacher(TeacherModel("mlp_small")).deploy()


def test_renderer_depth_equals_the_envs_ray_cast_camera(scene):
    course, model, renderer = scene
    base = ParkourEnv(1, terrain=course, depth_camera={"randomize": False}, reset_joint_noise=None, num_threads=1,
                      seed=0)
    data = mujoco.MjData(model)
    # at the spawn point, and close to the box, turned and tilted
    poses = [(1.0, 2.0, 0.42, 0.0, 0.0), (2.0, 1.8, 0.30, 0.4, 0.15), (1.7, 2.3, 0.35, -0.3, -0.1)]
    for x, y, z, yaw, pitch in poses:
        quat = _yaw_pitch_quat(yaw, pitch)
        base.sim.qpos[0, :7] = torch.tensor([x, y, z, *quat], dtype=torch.float64)
        data.qpos[:] = base.sim.qpos[0].numpy()
        mujoco.mj_forward(model, data)
        rendered = renderer(data)
        cast = base.depth_camera.render()[0, 0].numpy()
        difference = np.abs(rendered - cast)
        assert (cast < 2.9).mean() > 0.3  # the ground and the box are in view, not only the far clip
        assert np.percentile(difference, 99.5) < 1e-3 and difference.mean() < 1e-3
    # right after mj_step, whose kinematics lag qpos by a substep: the camera is where qpos puts it
    data.qvel[:6] = [1.0, 0.5, 0.0, 0.5, 1.0, 2.0]
    mujoco.mj_step(model, data, nstep=go2.DECIMATION)
    base.sim.qpos[0] = torch.from_numpy(data.qpos.copy())
    difference = np.abs(renderer(data) - base.depth_camera.render()[0, 0].numpy())
    assert np.percentile(difference, 99.5) < 1e-3 and difference.mean() < 1e-3


def _yaw_pitch_quat(yaw, pitch):
    q_yaw = yaw_to_quat(torch.tensor(yaw, dtype=torch.float64)).numpy()
    q_pitch = np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, q_yaw, q_pitch)
    return out


def test_a_paired_sim2sim_trial_follows_the_env_step_by_step(scene, small_student):
    # the env's start (reset joint noise and yaw), its eager policy on its ray-cast camera
    # against the deploy module on the Renderer's depth and the raw-MjData observations
    course, model, renderer = scene
    base = ParkourEnv(1, terrain=course, randomization=NOMINAL, curriculum=False, spawn_yaw_range=0.2,
                      depth_camera={"randomize": False}, num_threads=1, seed=0)
    env = TransformedEnv(base, student_env_transforms(small_student, noise=False, depth_mode="deploy"))
    td = env.reset()
    start = base.sim.qpos[0].numpy().copy()
    env_actions, env_base = [], []
    with torch.no_grad():
        for _ in range(20):
            td = small_student.policy(td)
            env_actions.append(td["action"][0].clamp(-go2.ACTION_CLIP, go2.ACTION_CLIP))
            td = env.step(td)
            env_base.append(base.sim.qpos[0, :3].clone())
            td = step_mdp(td)
    policy = StudentDeployPolicy(small_student)
    gaps = {}
    for torque_limited in (False, True):
        actions = []

        def recording_policy(*inputs):
            outputs = policy(*inputs)
            actions.append(outputs[1][0])
            return outputs

        config = Sim2SimConfig(trials=1, seconds=0.4, torque_limited_targets=torque_limited)
        with torch.no_grad():
            record = run_trial(recording_policy, model, course, renderer, config, seed=0, initial_qpos=start)
        assert len(actions) == 20
        gaps[torque_limited] = (max(float((a - b).abs().max()) for a, b in zip(actions, env_actions)),
                                float((record.base_pos.double() - torch.stack(env_base)).abs().max()))
    # the env's targets: the env's trajectory (the Renderer's depth is the ray casts' to ~1e-6 m)
    assert gaps[False][0] < 1e-5 and gaps[False][1] < 1e-6
    # the torque-limited targets differ while the reset's joint noise saturates a torque
    assert 0 < gaps[True][0] < 0.05 and gaps[True][1] < 1e-2


def test_a_nan_from_the_policy_stops_the_trial_and_holds_the_default_pose(scene):
    course, model, renderer = scene

    def broken(proprio, history, depth, state):
        nan = torch.full((1, 12), float("nan"))
        return nan, nan, torch.zeros(1, 2), state

    record = run_trial(broken, model, course, renderer, Sim2SimConfig(trials=1, seconds=1.0), seed=0)
    assert record.fell and record.safety_stop["reason"] == "NaN in the policy's output"
    assert record.safety_stop["held_upright"]  # it stood in the default pose


def test_roll_or_pitch_beyond_the_limit_stops_the_trial(scene, small_student):
    course, model, renderer = scene
    config = Sim2SimConfig(trials=1, seconds=2.0, safety_roll=0.002, safety_pitch=0.002, hold_seconds=0.5)
    with torch.no_grad():
        record = run_trial(StudentDeployPolicy(small_student), model, course, renderer, config, seed=1)
    assert record.fell and record.safety_stop is not None
    assert record.safety_stop["reason"].split()[0] in ("roll", "pitch")
    assert record.base_pos.shape[0] == record.safety_stop["step"] < config.max_steps


def test_sim2sim_and_env_report_the_box_figures(small_student):
    config = Sim2SimConfig(trials=2, seconds=0.3)
    with torch.no_grad():
        sim = run_sim2sim(StudentDeployPolicy(small_student), config)
    env = env_box_trials(small_student, config)
    for report in (sim, env):
        assert report["trials"] == 2 and len(report["per_trial"]) == 2
        assert report["success_rate"] == 0.0 and report["mean_time"] == pytest.approx(0.3)
        assert report["interval"][0] == 0.0 and 0 < report["interval"][1] < 1


def test_command_line_runs_an_artifact_and_writes_the_report(small_student, tmp_path, capsys):
    artifact = export_policy(StudentDeployPolicy(small_student), "torchscript", tmp_path / "student.pt")
    out = tmp_path / "report.json"
    assert main([f"artifact={artifact}", "trials=1", "seconds=0.2", f"out={out}"]) == 0
    assert "success rate" in capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["config"]["trials"] == 1 and list(report["results"]) == ["sim2sim (torchscript)"]


def test_bad_command_lines_are_one_line_errors(tmp_path, capsys):
    for argv, message in ((["artifact=x.pt", "trails=3"], "unknown option 'trails'; allowed: artifact"),
                          (["trials=3"], "artifact must be given"),
                          ([f"artifact={tmp_path}/missing.pt"], "no such file"),
                          (["artifact=x.pt", "trials=0"], "trials must be an integer >= 1, got 0")):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("sim2sim: error: ") and message in err and "\n" not in err
    teacher = export_policy(__import__("parkour_torchrl.deploy", fromlist=["TeacherDeployPolicy"])
                            .TeacherDeployPolicy(TeacherModel("mlp_small").eval()), "torchscript", tmp_path / "t.pt")
    with pytest.raises(SystemExit):
        main([f"artifact={teacher}"])
    assert "is a teacher artifact" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="reset_joint_noise"):
        parse_options(["artifact=a.pt", "reset_joint_noise=[1, 0]"])


def _student_checkpoint(student, path):
    from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint

    return save_checkpoint(make_training_checkpoint(iteration=0, model=student, optimizers={}), path)


def test_a_checkpoint_of_another_policy_than_the_artifacts_is_refused_before_the_run(small_student, tmp_path, capsys):
    from parkour_torchrl.deploy.export import load_artifact
    from parkour_torchrl.deploy.sim2sim import check_artifact_source

    artifact = export_policy(StudentDeployPolicy(small_student), "torchscript", tmp_path / "student.pt")
    torch.manual_seed(1)
    other = _student_checkpoint(StudentModel.from_teacher(TeacherModel("mlp_small")), tmp_path / "other.pt")
    with pytest.raises(SystemExit) as exit_info:
        main([f"artifact={artifact}", f"checkpoint={other}", "trials=1", "seconds=0.2"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"checkpoint={other} is not the policy artifact={artifact} was exported from" in err
    own = _student_checkpoint(small_student, tmp_path / "own.pt")
    check_artifact_source(load_artifact(artifact), StudentModel.from_checkpoint(own), own)  # its own passes


def test_an_out_that_cannot_be_written_is_refused_before_the_run(small_student, tmp_path, capsys):
    artifact = export_policy(StudentDeployPolicy(small_student), "torchscript", tmp_path / "student.pt")
    (tmp_path / "a_file").write_text("")
    for out in (tmp_path, tmp_path / "a_file" / "report.json"):
        with pytest.raises(SystemExit) as exit_info:
            main([f"artifact={artifact}", "trials=1", "seconds=0.2", f"out={out}"])
        assert exit_info.value.code == 2
        assert capsys.readouterr().err.startswith(f"sim2sim: error: out={out}")
