import math

import mujoco
import numpy as np
import pytest
import torch

from parkour_torchrl.envs.randomization import Randomization, RandomizationWriter, sample_randomization
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices, build_go2_model, go2_spec
from parkour_torchrl.sim.backends.mujoco_batch import MujocoBatchBackend


def subtree_masses(sim, body):
    """Each simulation's subtree mass of ``body``, as its own MjModel holds it."""
    return np.array([sim.env_model(i).body_subtreemass[body] for i in range(sim.num_envs)])


@pytest.fixture(scope="module")
def model():
    return build_go2_model()


def _standing(model, n):
    sim = MujocoBatchBackend(model, n, num_threads=1)
    idx = Go2Indices.from_model(model)
    sim.qpos[:, idx.joint_qpos] = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
    sim.ctrl[:, idx.actuators] = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
    sim.forward(torch.arange(n))
    return sim, idx


def test_tensors_are_live_views_of_the_batch(model):
    sim, _ = _standing(model, 3)
    batch = sim._batch  # this backend's own storage
    assert np.shares_memory(sim.qpos.numpy(), batch.bind("qpos"))
    before = sim.qpos.clone()
    assert not sim.step(4).any()
    assert not torch.equal(before, sim.qpos)  # stepping moved the views' contents
    assert float(batch.bind("time")[0]) == pytest.approx(4 * go2.SIM_DT)


def test_non_finite_state_is_reported_diverged_and_others_unaffected(model):
    sim_a, _ = _standing(model, 3)
    sim_b, _ = _standing(model, 3)
    sim_b.qvel[1, 0] = float("nan")
    ok_a, ok_b = sim_a.step(4), sim_b.step(4)
    assert ok_a.tolist() == [False, False, False]
    assert ok_b.tolist() == [False, True, False]
    assert torch.equal(sim_a.qpos[[0, 2]], sim_b.qpos[[0, 2]])
    sim_b.reset(torch.tensor([1]))
    sim_b.forward(torch.tensor([1]))
    assert not sim_b.step(4).any()


def test_per_env_gains_change_the_pd_torque(model):
    sim, idx = _standing(model, 2)
    writer = RandomizationWriter(sim, idx)
    params = sample_randomization(2, Randomization(kp_strength=(1.0, 1.0), kd_strength=(1.0, 1.0), friction=(1.0, 1.0),
                                                   com_offset=(0.0, 0.0), added_mass=(0.0, 0.0)),
                                  torch.Generator().manual_seed(0))
    params["kp_strength"][1] = 0.5
    writer.write(torch.arange(2), params)
    sim.ctrl[:, idx.actuators] += 0.1  # a 0.1 rad error on every joint
    sim.qvel.zero_()
    sim.forward(torch.arange(2))
    tau = sim.actuator_force[:, idx.actuators]
    torch.testing.assert_close(tau[0, :2], torch.full((2,), go2.KP * 0.1, dtype=torch.float64), rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(tau[1, :2], torch.full((2,), 0.5 * go2.KP * 0.1, dtype=torch.float64), rtol=1e-6, atol=1e-6)


def test_added_mass_is_felt_by_the_feet(model):
    sim, idx = _standing(model, 2)
    writer = RandomizationWriter(sim, idx)
    params = sample_randomization(2, Randomization(added_mass=(0.0, 0.0), com_offset=(0.0, 0.0)),
                                  torch.Generator().manual_seed(0))
    params["added_mass"][1] = 3.0
    writer.write(torch.arange(2), params)
    assert sim.model_field("body_mass")[1, idx.base_body].item() == pytest.approx(go2.BASE_MASS + 3.0)
    for _ in range(100):
        sim.step(4)
    fz = sim.sensordata[:, torch.as_tensor(idx.foot_sensor_adr) + 3].abs().sum(-1)
    assert fz[0].item() == pytest.approx(go2.TOTAL_MASS * 9.81, rel=0.05)
    assert fz[1].item() == pytest.approx((go2.TOTAL_MASS + 3.0) * 9.81, rel=0.05)


def test_randomised_friction_holds_the_base_on_an_incline(model):
    # Every robot collision geom gets the sampled friction, not only the feet: a Go2
    # lying on its back on a 15 degree incline (base box and legs on the plane, feet
    # in the air) stays put at friction 1.0 (> tan 15 deg = 0.27) and slides at 0.05.
    # With a frictionless base (condim 1 off the feet) both simulations slide ~1.2 m.
    tilt = math.radians(15.0)
    incline = [math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0]
    spec = go2_spec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], quat=incline)
    tilted = spec.compile()
    sim = MujocoBatchBackend(tilted, 2, num_threads=1)
    idx = Go2Indices.from_model(tilted)
    on_back = np.zeros(4)
    mujoco.mju_mulQuat(on_back, np.array(incline), np.array([0.0, 1.0, 0.0, 0.0]))
    base = slice(idx.base_qpos, idx.base_qpos + 7)
    sim.qpos[:, base] = torch.tensor([0.0, 0.0, go2.BASE_HALF_SIZE[2] / math.cos(tilt) + 1e-3, *on_back])
    pose = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
    sim.qpos[:, idx.joint_qpos] = pose
    sim.ctrl[:, idx.actuators] = pose
    params = sample_randomization(2, Randomization(com_offset=(0.0, 0.0), added_mass=(0.0, 0.0)),
                                  torch.Generator().manual_seed(0))
    params["friction"] = torch.tensor([0.05, 1.0], dtype=torch.float64)
    RandomizationWriter(sim, idx).write(torch.arange(2), params)
    friction = sim.model_field("geom_friction")[:, idx.collision_geoms, 0]
    torch.testing.assert_close(friction, params["friction"][:, None].expand_as(friction))
    sim.forward(torch.arange(2))
    start = sim.qpos[:, :3].clone()
    for _ in range(50):  # 1 s
        sim.step(4)
    slid = (sim.qpos[:, :3] - start).norm(dim=-1)
    assert slid[0] > 0.5 and slid[1] < 0.005


@pytest.mark.parametrize("call", ["step", "forward"])
def test_refreshed_constants_follow_the_written_mass_of_those_envs_only(model, call):
    sim, idx = _standing(model, 3)
    sim.model_field("body_mass")[1, idx.base_body] += 2.0
    sim.refresh_constants(torch.tensor([1]))
    sim.step(4) if call == "step" else sim.forward(torch.tensor([1]))
    subtree = subtree_masses(sim, idx.base_body)
    assert subtree[1] == pytest.approx(subtree[0] + 2.0) and subtree[2] == pytest.approx(subtree[0])
    sim.refresh_constants(torch.tensor([1]))  # refreshing again is idempotent
    sim.step(1)
    assert subtree_masses(sim, idx.base_body)[1] == pytest.approx(subtree[1])
