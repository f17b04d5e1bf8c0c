"""The Unitree Go2 as a MuJoCo model, built in code from the figures of :mod:`go2`.

:func:`go2_spec` returns a :class:`mujoco.MjSpec` holding one Go2 (free-floating base,
12 hinge joints in :data:`go2.JOINT_NAMES` order) with

* every body's mass, centre of mass, principal inertia and principal-axes orientation
  from Unitree's Go2 figures (:data:`go2.BASE_INERTIA`, :data:`go2.HIP_COM`, ...);
* the PD law of EP (``legged_gym/envs/base/legged_robot.py``, ``_compute_torques``) as 12
  MuJoCo *general* actuators, so that it acts at every physics substep inside ``mj_step``
  with no Python in between::

      tau = clip(s_p*Kp*ctrl - s_p*Kp*q - s_d*Kd*qdot, -tau_max, tau_max)

  (``ctrl`` is the joint-position target; ``gainprm[0] = s_p*Kp``, ``biasprm[1:3] =
  (-s_p*Kp, -s_d*Kd)``; per-env motor strengths are per-simulation copies of those two
  fields; ``forcerange`` is the Go2's torque limit; ``ctrl`` is not range limited);
* collision primitives with the paper's simplifications (base box, thigh box, one calf
  capsule, foot sphere; no hip or head collisions). Robot geoms collide only with the
  terrain (``contype``/``conaffinity`` bits) and outrank terrain geoms (``priority``),
  so that the robot decides the friction of every contact it makes: each robot
  collision geom (base, thighs, calves, feet) has condim 3 and the env's randomised
  friction coefficient, as Extreme Parkour applies it to every shape of the robot (a
  knee or calf on a box edge holds, it does not slide off frictionlessly);
* MuJoCo contact sensors (``reduce="netforce"``, ``data="found force"``) for the four
  feet and for every body of :data:`go2.COLLISION_BODIES`, so the env reads contact
  forces from ``sensordata`` without a Python loop over ``mjData.contact``.

A user can pass their own MJCF (e.g. Menagerie's ``unitree_go2/go2.xml``) as long as it
has the joint names of :data:`go2.JOINT_NAMES`, a free joint on body ``base`` and a foot
geom per leg named ``"<leg>_foot"`` or ``"<leg>"``; its actuators, sensors and keyframes
are replaced by the ones above and its collision geoms get the same contact filtering.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np

from parkour_torchrl.robots import go2

# Contact filtering: a contact happens when (contype_a & conaffinity_b) or (contype_b &
# conaffinity_a). Terrain geoms keep MuJoCo's default 1/1; robot geoms use 2/1, so
# robot-robot pairs give (2&1)|(2&1) = 0 (no self-collision) and robot-terrain pairs 1.
ROBOT_CONTYPE: int = 2
ROBOT_CONAFFINITY: int = 1
ROBOT_GEOM_PRIORITY: int = 1
# Sliding friction of every robot collision geom until the env's randomisation writes
# its own (per simulation, the same coefficient on every robot geom); torsional and
# rolling entries are MuJoCo's defaults and unused at condim 3.
DEFAULT_FRICTION: float = 1.0
# Sliding friction (condim 3) on every robot geom, not only the feet, as EP applies the
# friction to every robot shape. Its cost, measured 2026-12-15 07:11-07:33 UTC on the
# shared 2-core machine: a bare mujoco.batch of 256 random-policy envs (fallen robots
# lying on base and legs included) steps 4.5-5.6% slower than with condim 1 off the feet
# (medians of 21-41 interleaved pairs, box or Unitree inertias alike; same-model control
# 0.4-0.5%); 256 Go2s standing on their feet cost the same (31 pairs, median 1.00); the
# whole env benchmark process (python -m parkour_torchrl.benchmarks.envs) used 0.9% more
# CPU time at its default sizes (5 paired runs, 0.99-1.03) and 2.4% at 256 envs (8 runs,
# 1.02-1.05).
ROBOT_CONDIM: int = 3
# Contact softness of the robot's geoms (they have priority, so theirs is used). With
# MuJoCo's default (0.02, 1) and pyramidal cones a Go2 foot at friction 2.0 sinks 4 cm
# into the ground, deep enough for the calves to touch it while standing (a standing
# "collision"); elliptic cones and a 0.01 s time constant keep it at 2 mm for every
# friction of the randomisation range, at no measured cost per step.
ROBOT_SOLREF: tuple[float, float] = (0.01, 1.0)

FOOT_SENSOR_PREFIX = "contact_foot_"
COLLISION_SENSOR_PREFIX = "contact_body_"


def _signs(leg: str) -> tuple[float, float]:
    """(x sign, y sign) of a leg: front/left positive."""
    return (1.0 if leg[0] == "F" else -1.0), (1.0 if leg[1] == "L" else -1.0)


def _set_robot_collision(geom: mujoco.MjsGeom) -> None:
    """Terrain-only collisions, with the robot's contact parameters and friction."""
    geom.contype = ROBOT_CONTYPE
    geom.conaffinity = ROBOT_CONAFFINITY
    geom.priority = ROBOT_GEOM_PRIORITY
    geom.condim = ROBOT_CONDIM
    geom.solref = list(ROBOT_SOLREF)
    geom.friction = [DEFAULT_FRICTION, 0.005, 0.0001]


def _add_leg(base: mujoco.MjsBody, leg: str) -> None:
    sx, sy = _signs(leg)
    hip = base.add_body(
        name=f"{leg}_hip",
        pos=[sx * go2.HIP_OFFSET[0], sy * go2.HIP_OFFSET[1], go2.HIP_OFFSET[2]],
        mass=go2.HIP_MASS,
        ipos=list(go2.HIP_COM[leg]),
        iquat=list(go2.HIP_INERTIA_QUAT[leg]),
        inertia=list(go2.HIP_INERTIA),
        explicitinertial=True,
    )
    hip.add_joint(
        name=f"{leg}_hip_joint", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0],
        range=list(go2.JOINT_RANGE["hip"]), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        armature=go2.JOINT_ARMATURE,
    )
    thigh = hip.add_body(
        name=f"{leg}_thigh",
        pos=[go2.THIGH_OFFSET[0], sy * go2.THIGH_OFFSET[1], go2.THIGH_OFFSET[2]],
        mass=go2.THIGH_MASS,
        ipos=list(go2.THIGH_COM[leg]),
        iquat=list(go2.THIGH_INERTIA_QUAT[leg]),
        inertia=list(go2.THIGH_INERTIA),
        explicitinertial=True,
    )
    thigh_range = go2.JOINT_RANGE["front_thigh" if leg[0] == "F" else "rear_thigh"]
    thigh.add_joint(
        name=f"{leg}_thigh_joint", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
        range=list(thigh_range), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        armature=go2.JOINT_ARMATURE,
    )
    half = go2.THIGH_COLLISION_HALF_SIZE
    _set_robot_collision(
        thigh.add_geom(name=f"{leg}_thigh_collision", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=list(half), pos=[0, 0, -half[2]]),
    )
    calf = thigh.add_body(
        name=f"{leg}_calf",
        pos=list(go2.CALF_OFFSET),
        mass=go2.CALF_MASS,
        ipos=list(go2.CALF_COM[leg]),
        iquat=list(go2.CALF_INERTIA_QUAT[leg]),
        inertia=list(go2.CALF_INERTIA),
        explicitinertial=True,
    )
    calf.add_joint(
        name=f"{leg}_calf_joint", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
        range=list(go2.JOINT_RANGE["calf"]), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        armature=go2.JOINT_ARMATURE,
    )
    # One capsule from just below the knee to just above the foot sphere.
    foot = go2.FOOT_OFFSET
    calf_geom = calf.add_geom(name=f"{leg}_calf_collision", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                              size=[go2.CALF_COLLISION_RADIUS, 0, 0])
    calf_geom.fromto = [0.008, 0.0, -0.02, foot[0], foot[1], foot[2] + go2.FOOT_RADIUS + go2.CALF_COLLISION_RADIUS]
    _set_robot_collision(calf_geom)
    # The foot is its own (welded, massless) body so that its position and contacts
    # have a name; its mass and inertia are part of the calf's (Unitree's figures).
    foot_body = calf.add_body(name=f"{leg}_foot", pos=list(foot))
    foot_geom = foot_body.add_geom(name=f"{leg}_foot", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                   size=[go2.FOOT_RADIUS, 0, 0])
    foot_geom.density = 0.0  # massless: CALF_MASS already includes the foot
    _set_robot_collision(foot_geom)


def _build_own_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "go2_parkour"
    spec.compiler.degree = False  # joint ranges are in radians
    base = spec.worldbody.add_body(
        name=go2.BASE_BODY,
        pos=[0, 0, go2.SPAWN_HEIGHT],
        mass=go2.BASE_MASS,
        ipos=list(go2.BASE_COM),
        iquat=list(go2.BASE_INERTIA_QUAT),
        inertia=list(go2.BASE_INERTIA),
        explicitinertial=True,
    )
    base.add_freejoint(name="root")
    _set_robot_collision(
        base.add_geom(name="base_collision", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(go2.BASE_HALF_SIZE)),
    )
    for leg in go2.LEGS:
        _add_leg(base, leg)
    return spec


def _robot_bodies(spec: mujoco.MjSpec) -> list[mujoco.MjsBody]:
    base = spec.body(go2.BASE_BODY)
    out, stack = [], [base]
    while stack:
        body = stack.pop()
        out.append(body)
        stack.extend(body.bodies)
    return out


def foot_geom_name(spec_or_model: mujoco.MjSpec | mujoco.MjModel, leg: str) -> str:
    """Name of the foot geom of ``leg``: ``"<leg>_foot"`` or, as in Menagerie, ``"<leg>"``."""
    for name in (f"{leg}_foot", leg):
        found = spec_or_model.geom(name) is not None if isinstance(spec_or_model, mujoco.MjSpec) else _has_geom(spec_or_model, name)
        if found:
            return name
    raise ValueError(f"no foot geom for leg {leg!r}: expected a geom named {leg + '_foot'!r} or {leg!r}")


def _has_geom(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) >= 0


def _adopt_user_spec(path: str | os.PathLike) -> mujoco.MjSpec:
    if not os.path.isfile(path):
        raise ValueError(f"mjcf_path={str(path)!r} is not a file")
    spec = mujoco.MjSpec.from_file(str(path))
    missing = [n for n in go2.JOINT_NAMES if spec.joint(n) is None]
    if missing:
        raise ValueError(f"mjcf_path={str(path)!r} lacks the Go2 joints {missing}; expected all of {go2.JOINT_NAMES}")
    base = spec.body(go2.BASE_BODY)
    if base is None or not any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in base.joints):
        raise ValueError(f"mjcf_path={str(path)!r} needs a body named {go2.BASE_BODY!r} with a free joint")
    # Our PD actuators and contact sensors replace the file's; keyframes sized for the
    # file's actuators would no longer compile.
    for element in [*spec.actuators, *spec.sensors, *spec.keys]:
        spec.delete(element)
    foot_names = {foot_geom_name(spec, leg) for leg in go2.LEGS}
    for body in _robot_bodies(spec):
        for geom in body.geoms:
            if geom.name in foot_names or geom.contype or geom.conaffinity:
                _set_robot_collision(geom)
    for name in go2.JOINT_NAMES:
        spec.joint(name).damping = [0.0, 0.0, 0.0]  # the PD law carries all the damping
    return spec


def _add_pd_actuators(spec: mujoco.MjSpec) -> None:
    for name, tau_max in zip(go2.JOINT_NAMES, go2.TORQUE_LIMIT_VEC):
        act = spec.add_actuator(name=name.replace("_joint", "_motor"), target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = np.zeros(10)
        gain[0] = go2.KP
        bias = np.zeros(10)
        bias[1], bias[2] = -go2.KP, -go2.KD
        act.gainprm = gain
        act.biasprm = bias
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-tau_max, tau_max]


def _add_contact_sensor(spec: mujoco.MjSpec, name: str, objtype: mujoco.mjtObj, objname: str) -> None:
    sensor = spec.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=objtype, objname=objname)
    # intprm = (data bits, reduce, num): found|force, netforce, one slot, as the
    # XML ``data="found force" reduce="netforce"`` compiles to.
    data_bits = (1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)) | (1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE))
    sensor.intprm = [data_bits, 3, 1]


def _add_contact_sensors(spec: mujoco.MjSpec) -> None:
    feet = {foot_geom_name(spec, leg) for leg in go2.LEGS}
    for leg in go2.LEGS:
        _add_contact_sensor(spec, FOOT_SENSOR_PREFIX + leg, mujoco.mjtObj.mjOBJ_GEOM, foot_geom_name(spec, leg))
    for body_name in go2.COLLISION_BODIES:
        body = spec.body(body_name)
        if body is None:
            raise ValueError(f"the robot model has no body {body_name!r}; expected all of {go2.COLLISION_BODIES}")
        if not any(g.name in feet for g in body.geoms):
            _add_contact_sensor(spec, COLLISION_SENSOR_PREFIX + body_name, mujoco.mjtObj.mjOBJ_BODY, body_name)
            continue
        # A body that also holds a foot (Menagerie's calf): one sensor per other colliding
        # geom, so that standing on the foot is not a collision.
        colliding = [g for g in body.geoms if g.name not in feet and (g.contype or g.conaffinity)]
        for k, geom in enumerate(colliding):
            if not geom.name:
                geom.name = f"{body_name}_collision_{k}"
            _add_contact_sensor(spec, f"{COLLISION_SENSOR_PREFIX}{body_name}#{k}", mujoco.mjtObj.mjOBJ_GEOM, geom.name)


def go2_spec(mjcf_path: str | os.PathLike | None = None) -> mujoco.MjSpec:
    """The Go2 with PD actuators and contact sensors, as an editable :class:`mujoco.MjSpec`.

    The spec holds only the robot (no ground): add terrain geoms to ``spec.worldbody``
    (they collide with the robot under MuJoCo's default ``contype=conaffinity=1``) and
    call ``spec.compile()``.

    Args:
        mjcf_path: an MJCF file of a Go2 to use instead of the built-in model; it must
            have the joints of :data:`go2.JOINT_NAMES`, a free joint on body ``base``
            and one foot geom per leg (``"FL_foot"`` or ``"FL"``, ...). ``None`` builds
            the model from the figures of :mod:`parkour_torchrl.robots.go2`.

    Returns:
        The spec, with ``option.timestep = go2.SIM_DT``.

    Raises:
        ValueError: if ``mjcf_path`` is not a file or lacks a joint, body or foot geom.

    Examples:
        >>> import mujoco
        >>> from parkour_torchrl.robots.go2_model import go2_spec
        >>> spec = go2_spec()
        >>> _ = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
        >>> model = spec.compile()
        >>> model.nu, model.nq
        (12, 19)
    """
    spec = _build_own_spec() if mjcf_path is None else _adopt_user_spec(mjcf_path)
    spec.option.timestep = go2.SIM_DT
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # see ROBOT_SOLREF
    # Solver: MuJoCo's defaults (Newton, iterations 100, tolerance 1e-8) are kept on
    # purpose. Newton converges in 1-2 iterations on these few contacts, so the caps
    # that locomotion setups use (iterations 4-10, ls_iterations 8-20) never bind:
    # measured on 256 simulations of random-action states, 2 threads, bare
    # mujoco.batch, 2026-12-13 (load 2.8-4): default 7.4k/7.0k env steps/s, iterations
    # 10 + ls 20: 7.5k/6.1k, 4 + 8: 7.3k/5.0k, CG solver: 6.2k/6.6k (two passes each);
    # pyramidal cones were no faster (7.5k/7.1k) and let the feet sink 4 cm. A single
    # standing Go2 costs ~17-19 us per mj_step here, about 8 us of it contact and
    # constraint work, the rest kinematics, collision and sensors; dropping the contact
    # sensors, the four massless foot bodies or the terrain's safety floor each moved
    # the bare rate by under 10% (within the noise of the shared machine).
    _add_pd_actuators(spec)
    _add_contact_sensors(spec)
    return spec


def build_go2_model(mjcf_path: str | os.PathLike | None = None, *, ground: bool = True) -> mujoco.MjModel:
    """Compile the Go2 of :func:`go2_spec`, optionally on a flat ground plane at z = 0.

    Args:
        mjcf_path: see :func:`go2_spec`.
        ground: whether to add an infinite plane at z = 0.

    Returns:
        The compiled model.

    Examples:
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> model = build_go2_model()
        >>> round(float(model.body_subtreemass[1]), 1)
        15.2
    """
    spec = go2_spec(mjcf_path)
    if ground:
        spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    return spec.compile()


@dataclass(frozen=True)
class Go2Indices:
    """Addresses of the Go2's parts inside a compiled model, in the library's orders.

    Every array is ordered as :data:`go2.JOINT_NAMES`, :data:`go2.LEGS` or
    :data:`go2.COLLISION_BODIES`, whatever the order of the model's own elements.

    Examples:
        >>> from parkour_torchrl.robots.go2_model import build_go2_model, Go2Indices
        >>> idx = Go2Indices.from_model(build_go2_model())
        >>> idx.joint_qpos.tolist()[:3], idx.base_qpos
        ([7, 8, 9], 0)
    """

    base_body: int
    base_qpos: int  # first of the 7 free-joint qpos (xyz, quat wxyz)
    base_qvel: int  # first of the 6 free-joint dofs (world linear, body angular)
    joint_qpos: np.ndarray  # (12,)
    joint_qvel: np.ndarray  # (12,)
    actuators: np.ndarray  # (12,)
    foot_geoms: np.ndarray  # (4,)
    collision_geoms: np.ndarray  # every robot geom that collides (feet included), ascending
    foot_bodies: np.ndarray  # (4,) body holding each foot geom
    foot_sensor_adr: np.ndarray  # (4,) sensordata address of (found, fx, fy, fz)
    collision_sensor_adr: np.ndarray  # (S,) one per collision body, or per geom of a body holding a foot
    collision_sensor_body: np.ndarray  # (S,) index into go2.COLLISION_BODIES of each sensor
    robot_bodies: np.ndarray  # every body of the robot's tree

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "Go2Indices":
        """Resolve the addresses by name; raises ValueError naming a missing element."""

        def ident(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise ValueError(f"model has no {kind.name[6:].lower()} named {name!r}")
            return i

        base = ident(mujoco.mjtObj.mjOBJ_BODY, go2.BASE_BODY)
        free = [j for j in range(model.njnt) if model.jnt_bodyid[j] == base and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if not free:
            raise ValueError(f"body {go2.BASE_BODY!r} has no free joint")
        joints = [ident(mujoco.mjtObj.mjOBJ_JOINT, n) for n in go2.JOINT_NAMES]
        actuators = np.empty(go2.NUM_JOINTS, dtype=np.int64)
        for k, j in enumerate(joints):
            hits = np.flatnonzero((model.actuator_trnid[:, 0] == j) & (model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT))
            if hits.size != 1:
                raise ValueError(f"joint {go2.JOINT_NAMES[k]!r} needs exactly one actuator, found {hits.size}")
            actuators[k] = hits[0]
        feet = [ident(mujoco.mjtObj.mjOBJ_GEOM, foot_geom_name(model, leg)) for leg in go2.LEGS]

        def sensor_adr(name: str) -> int:
            return int(model.sensor_adr[ident(mujoco.mjtObj.mjOBJ_SENSOR, name)])

        robot = [b for b in range(model.nbody) if model.body_rootid[b] == model.body_rootid[base]]
        robot_set = set(robot)
        colliding = [g for g in range(model.ngeom)
                     if model.geom_bodyid[g] in robot_set and (model.geom_contype[g] or model.geom_conaffinity[g])]
        collision_adr, collision_body = [], []
        names = [model.sensor(s).name for s in range(model.nsensor)]
        for k, body in enumerate(go2.COLLISION_BODIES):
            prefix = COLLISION_SENSOR_PREFIX + body
            matches = [n for n in names if n == prefix or n.startswith(prefix + "#")]
            if not matches:
                raise ValueError(f"model has no contact sensor for body {body!r} (named {prefix!r})")
            for name in matches:
                collision_adr.append(sensor_adr(name))
                collision_body.append(k)
        return cls(
            base_body=base,
            base_qpos=int(model.jnt_qposadr[free[0]]),
            base_qvel=int(model.jnt_dofadr[free[0]]),
            joint_qpos=np.array([model.jnt_qposadr[j] for j in joints]),
            joint_qvel=np.array([model.jnt_dofadr[j] for j in joints]),
            actuators=actuators,
            foot_geoms=np.array(feet),
            collision_geoms=np.array(colliding, dtype=np.int64),
            foot_bodies=np.array([model.geom_bodyid[g] for g in feet]),
            foot_sensor_adr=np.array([sensor_adr(FOOT_SENSOR_PREFIX + leg) for leg in go2.LEGS]),
            collision_sensor_adr=np.array(collision_adr),
            collision_sensor_body=np.array(collision_body),
            robot_bodies=np.array(robot),
        )
