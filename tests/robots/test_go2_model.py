import mujoco
import numpy as np
import pytest

from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import (
    DEFAULT_FRICTION,
    ROBOT_CONAFFINITY,
    ROBOT_CONDIM,
    ROBOT_CONTYPE,
    ROBOT_GEOM_PRIORITY,
    Go2Indices,
    build_go2_model,
    go2_spec,
)


@pytest.fixture(scope="module")
def model():
    return build_go2_model()


def _stand(model, seconds):
    """Run the PD law holding the default pose; return (data, max |base xy drift|, heights)."""
    data = mujoco.MjData(model)
    idx = Go2Indices.from_model(model)
    data.qpos[idx.joint_qpos] = go2.DEFAULT_JOINT_POS_VEC
    data.ctrl[idx.actuators] = go2.DEFAULT_JOINT_POS_VEC
    heights, drift = [], 0.0
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        heights.append(data.qpos[idx.base_qpos + 2])
        drift = max(drift, float(np.abs(data.qpos[idx.base_qpos : idx.base_qpos + 2]).max()))
    return data, drift, np.asarray(heights)


def test_total_mass_is_the_go2s(model):
    assert model.body_subtreemass[model.body(go2.BASE_BODY).id] == pytest.approx(go2.TOTAL_MASS, abs=1e-6)
    assert go2.TOTAL_MASS == pytest.approx(15.206408, abs=1e-9)  # Unitree's figures, base + 4 legs


def _unitree_figures():
    """Body name -> (mass, COM, principal inertia, principal-axes quaternion) of go2.py."""
    figures = {go2.BASE_BODY: (go2.BASE_MASS, go2.BASE_COM, go2.BASE_INERTIA, go2.BASE_INERTIA_QUAT)}
    for leg in go2.LEGS:
        figures[f"{leg}_hip"] = (go2.HIP_MASS, go2.HIP_COM[leg], go2.HIP_INERTIA, go2.HIP_INERTIA_QUAT[leg])
        figures[f"{leg}_thigh"] = (go2.THIGH_MASS, go2.THIGH_COM[leg], go2.THIGH_INERTIA, go2.THIGH_INERTIA_QUAT[leg])
        figures[f"{leg}_calf"] = (go2.CALF_MASS, go2.CALF_COM[leg], go2.CALF_INERTIA, go2.CALF_INERTIA_QUAT[leg])
    return figures


def _body_frame_inertia(model, name):
    """The body's 3x3 inertia tensor about its COM, in the body frame."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body(name).iquat)
    rot = rot.reshape(3, 3)
    return rot @ np.diag(model.body(name).inertia) @ rot.T


def test_body_inertials_are_unitrees_go2_figures(model):
    for name, (mass, com, diag, quat) in _unitree_figures().items():
        body = model.body(name)
        assert body.mass[0] == mass, name
        np.testing.assert_array_equal(body.ipos, com, err_msg=name)
        np.testing.assert_array_equal(body.inertia, diag, err_msg=name)
        np.testing.assert_allclose(body.iquat, np.asarray(quat) / np.linalg.norm(quat), atol=1e-12, err_msg=name)
    for foot in go2.FOOT_BODIES:  # part of the calf's figures
        assert model.body(foot).mass[0] == 0.0
    # The base's principal axes are nearly its roll, pitch and yaw axes (the quaternion
    # swaps x and z): roll 0.0245, pitch 0.098, yaw 0.107 kg m^2 about the base axes
    # (a uniform box of the collision size gave 0.0126 roll).
    base = _body_frame_inertia(model, go2.BASE_BODY)
    np.testing.assert_allclose(np.diag(base), [0.0245, 0.0981, 0.1070], atol=1e-4)
    assert np.abs(base - np.diag(np.diag(base))).max() < 2e-3


@pytest.mark.parametrize("link", ["hip", "thigh", "calf"])
def test_right_and_rear_legs_mirror_the_front_left_inertia(model, link):
    # A transcription check of go2.py's per-leg figures: right legs are the left ones
    # mirrored in y; rear hips the front ones mirrored in x (rear thighs and calves are
    # the front ones'). The quaternions differ by a relabelling of principal axes, so
    # the tensors, not the quaternions, are compared.
    reference = _body_frame_inertia(model, f"FL_{link}")
    reference_com = model.body(f"FL_{link}").ipos
    for leg in go2.LEGS:
        mirror = np.diag([-1.0 if (leg[0] == "R" and link == "hip") else 1.0, -1.0 if leg[1] == "R" else 1.0, 1.0])
        np.testing.assert_allclose(_body_frame_inertia(model, f"{leg}_{link}"), mirror @ reference @ mirror,
                                   atol=1e-5 * np.abs(reference).max(), err_msg=leg)
        np.testing.assert_allclose(model.body(f"{leg}_{link}").ipos, mirror @ reference_com, atol=1e-12, err_msg=leg)


def test_joints_actuators_and_limits_follow_go2_constants(model):
    idx = Go2Indices.from_model(model)
    assert model.opt.timestep == go2.SIM_DT
    for k, name in enumerate(go2.JOINT_NAMES):
        joint = model.joint(name)
        kind = name.split("_")[1]
        key = kind if kind != "thigh" else ("front_thigh" if name[0] == "F" else "rear_thigh")
        np.testing.assert_allclose(joint.range, go2.JOINT_RANGE[key])
        act = idx.actuators[k]
        assert model.actuator_trnid[act, 0] == joint.id
        np.testing.assert_allclose(model.actuator_forcerange[act], [-go2.TORQUE_LIMIT_VEC[k], go2.TORQUE_LIMIT_VEC[k]])
        assert model.actuator_gainprm[act, 0] == go2.KP
        np.testing.assert_allclose(model.actuator_biasprm[act, :3], [0.0, -go2.KP, -go2.KD])


def test_pd_actuator_is_the_spec_pd_law_and_clips_at_torque_limit(model):
    data = mujoco.MjData(model)
    idx = Go2Indices.from_model(model)
    q = np.asarray(go2.DEFAULT_JOINT_POS_VEC)
    data.qpos[idx.joint_qpos] = q
    data.qvel[idx.joint_qvel] = 0.3
    target = q + 0.05
    target[2] = q[2] + 2.0  # FL calf: 40 * 2 = 80 N m > 45.43, must clip
    data.ctrl[idx.actuators] = target
    mujoco.mj_forward(model, data)
    tau = data.actuator_force[idx.actuators]
    expected = np.clip(go2.KP * (target - q) - go2.KD * 0.3, -np.asarray(go2.TORQUE_LIMIT_VEC), go2.TORQUE_LIMIT_VEC)
    np.testing.assert_allclose(tau, expected, atol=1e-9)
    assert tau[2] == pytest.approx(go2.TORQUE_LIMIT["calf"])


def test_every_robot_collision_geom_has_friction_and_robot_never_collides_with_itself(model):
    idx = Go2Indices.from_model(model)
    robot = set(idx.robot_bodies.tolist())
    colliding = [g for g in range(model.ngeom)
                 if model.geom_bodyid[g] in robot and (model.geom_contype[g] or model.geom_conaffinity[g])]
    # Base, and per leg thigh, calf and foot: all of them, feet included, in collision_geoms.
    assert idx.collision_geoms.tolist() == colliding and len(colliding) == 1 + 3 * len(go2.LEGS)
    assert set(idx.foot_geoms.tolist()) <= set(colliding)
    for g in colliding:
        assert (model.geom_contype[g], model.geom_conaffinity[g]) == (ROBOT_CONTYPE, ROBOT_CONAFFINITY)
        # Every shape has friction (EP), not only the feet.
        assert model.geom_condim[g] == ROBOT_CONDIM == 3
        assert model.geom_friction[g, 0] == DEFAULT_FRICTION
        assert model.geom_priority[g] == ROBOT_GEOM_PRIORITY
    # No hip collisions in the simplified model.
    for leg in go2.LEGS:
        assert model.body_geomnum[model.body(f"{leg}_hip").id] == 0


def test_contacts_of_base_thighs_and_calves_have_friction(model):
    # Sunk to 5 cm above the ground in the default pose, every collision geom of the
    # robot touches the plane. MuJoCo's own contacts then carry condim 3 and the robot
    # geom's friction (it outranks the plane) for all of them, not only the feet.
    data = mujoco.MjData(model)
    idx = Go2Indices.from_model(model)
    data.qpos[idx.base_qpos : idx.base_qpos + 7] = [0, 0, 0.05, 1, 0, 0, 0]
    data.qpos[idx.joint_qpos] = go2.DEFAULT_JOINT_POS_VEC
    mujoco.mj_forward(model, data)
    touching = set()
    for c in data.contact[: data.ncon]:
        robot_geom = c.geom1 if c.geom1 in idx.collision_geoms else c.geom2
        touching.add(int(robot_geom))
        assert c.dim == 3, model.geom(robot_geom).name
        assert c.friction[0] == model.geom_friction[robot_geom, 0]
    assert touching == set(idx.collision_geoms.tolist())


def test_standing_under_pd_settles_without_drift_for_5s(model):
    data, drift, heights = _stand(model, 5.0)
    assert np.isfinite(data.qpos).all()
    final = heights[-1]
    assert 0.22 < final < 0.36
    assert np.ptp(heights[-200:]) < 2e-3  # settled: last second is still
    assert drift < 0.05
    up = data.xmat[model.body(go2.BASE_BODY).id].reshape(3, 3)[:, 2]
    assert up[2] > 0.99
    idx = Go2Indices.from_model(model)
    foot_fz = np.abs(data.sensordata[idx.foot_sensor_adr + 3])
    # The four feet carry the robot's weight, read from the contact sensors.
    assert foot_fz.sum() == pytest.approx(go2.TOTAL_MASS * 9.81, rel=0.05)
    collision_found = data.sensordata[idx.collision_sensor_adr]
    assert (collision_found == 0).all()


MINIMAL_GO2_MJCF = """
<mujoco model="user_go2">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 0.4">
      <freejoint/>
      <geom type="box" size="0.19 0.05 0.06" mass="7"/>
      <geom type="sphere" size="0.05" pos="0.25 0 0" contype="0" conaffinity="0" mass="0.1"/>
      {legs}
    </body>
  </worldbody>
  <actuator><motor joint="FL_hip_joint"/></actuator>
  <keyframe><key name="home" qpos="{home}" ctrl="0"/></keyframe>
</mujoco>
"""

LEG_MJCF = """
<body name="{leg}_hip" pos="{x} {y} 0">
  <joint name="{leg}_hip_joint" axis="1 0 0" range="-1 1"/>
  <geom type="sphere" size="0.03" mass="0.6" contype="0" conaffinity="0"/>
  <body name="{leg}_thigh" pos="0 {y2} 0">
    <joint name="{leg}_thigh_joint" axis="0 1 0" range="-1.5 3.4"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.015" mass="1.1"/>
    <body name="{leg}_calf" pos="0 0 -0.213">
      <joint name="{leg}_calf_joint" axis="0 1 0" range="-2.7 -0.84"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.01" mass="0.1"/>
      <geom type="capsule" fromto="0 0 -0.1 0 0 -0.19" size="0.01" mass="0.1"/>
      <geom name="{leg}" type="sphere" size="0.022" pos="0 0 -0.213" mass="0.04"/>
    </body>
  </body>
</body>
"""


def test_user_mjcf_with_the_same_joint_names_is_adopted(tmp_path):
    legs = "".join(
        LEG_MJCF.format(leg=leg, x=0.19 if leg[0] == "F" else -0.19, y=0.05 if leg[1] == "L" else -0.05,
                        y2=0.09 if leg[1] == "L" else -0.09)
        for leg in go2.LEGS
    )
    home = " ".join(["0 0 0.4 1 0 0 0"] + ["0 0.8 -1.5"] * 4)
    path = tmp_path / "my_go2.xml"
    path.write_text(MINIMAL_GO2_MJCF.format(legs=legs, home=home))
    spec = go2_spec(path)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    model = spec.compile()
    idx = Go2Indices.from_model(model)
    assert model.nu == go2.NUM_JOINTS and model.nkey == 0  # its motor and keyframe were replaced
    assert [model.actuator(a).name for a in idx.actuators][0] == "FL_hip_motor"
    assert model.geom(idx.foot_geoms[0]).name == "FL"
    # Its feet and its other colliding geoms alike get condim 3 and the robot's friction.
    assert (model.geom_condim[idx.collision_geoms] == 3).all()
    assert idx.collision_geoms.size == 1 + 4 * 4  # base box; per leg thigh, two calf geoms, foot
    np.testing.assert_array_equal(model.geom_friction[idx.collision_geoms, 0], DEFAULT_FRICTION)
    visual = [g for g in range(model.ngeom) if model.geom_bodyid[g] == idx.base_body and model.geom_contype[g] == 0]
    assert len(visual) == 1  # its non-colliding geom stays non-colliding
    # The calf holds the foot: its collision sensors watch the calf's other geoms only.
    calf_sensor = model.sensor("contact_body_FL_calf#1")
    assert model.sensor_objtype[calf_sensor.id] == mujoco.mjtObj.mjOBJ_GEOM
    assert idx.collision_sensor_adr.size == 5 + 4 * 2  # base, 4 thighs, 2 geoms per calf
    data, drift, heights = _stand(model, 1.0)
    assert np.isfinite(data.qpos).all() and heights[-1] > 0.15
    assert np.abs(data.sensordata[idx.foot_sensor_adr + 3]).sum() > 50.0  # feet carry it
    assert (data.sensordata[idx.collision_sensor_adr] == 0).all()  # standing is no collision


def test_user_mjcf_missing_joints_raises_naming_them(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text('<mujoco><worldbody><body name="base"><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    with pytest.raises(ValueError, match="FL_hip_joint"):
        go2_spec(path)
    with pytest.raises(ValueError, match="not a file"):
        go2_spec(tmp_path / "nope.xml")
