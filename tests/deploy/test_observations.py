import math

import mujoco
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from parkour_torchrl.deploy.observations import DeployObservations, ProprioHistory, read_robot_state
from parkour_torchrl.deploy.mujoco_trial import deploy_scene
from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.modules.teacher import PROPRIO_HISTORY_KEY, teacher_env_transforms
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.terrain import make_box_course

NOMINAL = {"friction": (1.0, 1.0), "com_offset": (0.0, 0.0), "added_mass": (0.0, 0.0), "kp_strength": (1.0, 1.0),
           "kd_strength": (1.0, 1.0), "command_vel": (0.5, 0.5), "push_interval_s": None}


@pytest.fixture(scope="module")
def parity_runs():
    """The env and the plain-MuJoCo deploy code stepped with the same scripted actions from the same state."""
    course = make_box_course(0.32)
    base = ParkourEnv(1, terrain=course, randomization=NOMINAL, curriculum=False, reset_joint_noise=(0.0, 0.9),
                      spawn_yaw_range=0.3, obs_refresh_steps=1, num_threads=1, seed=3)
    env = TransformedEnv(base, teacher_env_transforms(noise=False, episode_stats=False))
    td = env.reset()
    model = deploy_scene(course)
    data = mujoco.MjData(model)
    data.qpos[:] = base.sim.qpos[0].numpy()  # the env's reset state: joint noise and yaw
    data.ctrl[:] = base.sim.ctrl[0].numpy()
    mujoco.mj_forward(model, data)
    observations = DeployObservations(model, course.goals[0, 0], command_vel=0.5)
    proprio, history = observations.reset(data)
    rows = [(td["critic", "proprio"][0], td[PROPRIO_HISTORY_KEY][0], td["heading"][0], proprio, history,
             observations.heading(), base.sim.qpos[0].clone(), torch.from_numpy(data.qpos.copy()))]
    actuators = list(Go2Indices.from_model(model).actuators)
    for step in range(40):
        action = 1.5 * torch.sin(torch.arange(12) + 0.4 * step).float()[None]  # a scripted gait-like motion
        td["action"] = action
        td = env.step(td)
        data.ctrl[actuators] = (torch.tensor(go2.DEFAULT_JOINT_POS_VEC) + go2.ACTION_SCALE * action[0].double()).numpy()
        mujoco.mj_step(model, data, nstep=go2.DECIMATION)
        proprio, history, _ = observations.step(data, action[0])
        nxt = td["next"]
        rows.append((nxt["critic", "proprio"][0], nxt[PROPRIO_HISTORY_KEY][0], nxt["heading"][0], proprio, history,
                     observations.heading(), base.sim.qpos[0].clone(), torch.from_numpy(data.qpos.copy())))
        td = step_mdp(td)
    return rows


def test_the_deploy_scene_steps_the_envs_physics(parity_runs):
    # same model (plus a camera), same PD actuators and decimation: the same trajectory
    worst = max(float((env_q - deploy_q).abs().max()) for *_, env_q, deploy_q in parity_runs)
    assert worst < 1e-6


def test_proprio_history_and_heading_from_mjdata_equal_the_envs(parity_runs):
    contacts = 0
    for env_proprio, env_history, env_heading, proprio, history, heading, _, _ in parity_runs:
        assert torch.allclose(proprio, env_proprio, atol=1e-5)
        assert torch.allclose(history, env_history, atol=1e-5)
        assert torch.allclose(heading, env_heading, atol=1e-5)
        contacts += int((proprio[-4:] > 0).sum())
    assert contacts > 0  # the feet landed: the contact filter was exercised


def test_read_robot_state_reads_the_mujoco_conventions():
    from parkour_torchrl.robots.go2_model import build_go2_model

    model = build_go2_model()
    data = mujoco.MjData(model)
    data.qpos[2] = 0.42
    data.qpos[3:7] = [math.cos(0.25), 0.0, 0.0, math.sin(0.25)]  # yaw 0.5 rad
    data.qvel[0] = 1.0  # world x velocity
    mujoco.mj_forward(model, data)
    state = read_robot_state(model, data)
    assert math.isclose(float(state.yaw[0]), 0.5, abs_tol=1e-9)
    assert torch.allclose(state.base_lin_vel[0], torch.tensor([math.cos(0.5), -math.sin(0.5), 0.0],
                                                              dtype=torch.float64), atol=1e-9)


def test_history_is_padded_with_the_first_vector_oldest_first():
    history = ProprioHistory()
    first = torch.arange(48.0)
    assert torch.equal(history.reset(first), first.repeat(10))
    out = history.push(first + 1)
    assert torch.equal(out, first.repeat(10))  # the current vector is not part of its own history
    out = history.push(first + 2)
    assert torch.equal(out[-48:], first + 1) and torch.equal(out[:48], first)
