"""What a depth camera's rays can hit, per env: the planes and the boxes inside its view frustum.

``mj_ray`` tests every ray against every geom of the model: a ray over the Go2 on a
tile of the small grid loops over 49 geoms (13 of the robot, 35 pool boxes and the
floor), and on ``mujoco.batch`` each geom costs a ray ~2 ns when its group skips it
and ~4 ns when it is tested, whether or not the ray can reach it: ~75% of a capture
went to boxes out of the camera's view or range (docs/student.md, "The camera's ray
cast"). :class:`FrustumBoxScene` casts the camera's rays into a second, small
``mujoco.batch.Batch`` instead: the model's planes and ``K`` box slots (no robot), into
which each capture copies, per env, only the boxes whose convex hull meets the
camera's frustum between depth 0 and ``far``. The rays are MuJoCo's (``mj_ray``) against
the same boxes and planes at the same world poses, so the image is the whole scene's
to rounding (the poses are composed here in float64 rather than by ``mj_kinematics``;
``tests/sensors/test_depth_camera.py`` holds the two images within 1e-5 m).

Why the culling is exact: a box is left out only when all 8 of its corners lie outside
one of the frustum's six half-spaces (behind the camera, beyond ``far`` in depth, or
past a side of the image, taken at the pixels' outer edges, half a pixel beyond the
outermost rays); the box is their convex hull, so no ray of the image meets it, or
meets it only beyond ``far``, where the image reads ``far`` anyway.

It serves a scene of boxes and planes on static bodies, besides the tree the camera
excludes (the pool terrain); :func:`unsupported_reason` says why another scene (height
fields, meshes, moving bodies, a backend other than ``mujoco_batch``) is not, and the
camera then casts against the whole model as before.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
from mujoco import batch as mjbatch

from parkour_torchrl.sim.backends.mujoco_batch import batch_ray_distances
from parkour_torchrl.sim.ops import quat_multiply, quat_rotate

__all__ = ["FrustumBoxScene", "unsupported_reason"]

_BOX, _PLANE = int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_PLANE)
# the ray scene's geom groups: a slot shows in group 0 and is parked in group 1, which the
# cast's mask skips (an unused slot then costs a ray the group check alone)
_SHOWN, _PARKED = 0, 1
_RAY_MASK = np.array([1, 0, 1, 1, 1, 1], dtype=np.uint8)
# the slot fields a capture writes per env; geom_sameframe is set to NONE once, so that
# kinematics places every slot by its geom_pos and geom_quat (the compiler marks an
# unrotated geom as sharing its body's frame, and kinematics then ignores both)
_SLOT_FIELDS = ("geom_pos", "geom_quat", "geom_size", "geom_rbound", "geom_aabb", "geom_group")
_CORNER_SIGNS = torch.tensor([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)],
                             dtype=torch.float64)


def _tree_mask(model: mujoco.MjModel, root: int | None) -> np.ndarray:
    in_tree = np.zeros(model.nbody, dtype=bool)
    if root is not None:
        in_tree[root] = True
        for body in range(root + 1, model.nbody):  # MuJoCo numbers a parent before its children
            in_tree[body] = in_tree[model.body_parentid[body]]
    return in_tree


def _seen_geoms(model: mujoco.MjModel, exclude_tree: int | None) -> np.ndarray:
    """The geoms ``mj_ray`` can hit outside ``exclude_tree``: not fully transparent (``ray_eliminate``)."""
    alpha = model.geom_rgba[:, 3].copy()
    textured = model.geom_matid >= 0
    alpha[textured] = model.mat_rgba[model.geom_matid[textured], 3]
    return np.flatnonzero(~_tree_mask(model, exclude_tree)[model.geom_bodyid] & (alpha != 0))


def unsupported_reason(sim, exclude_tree: int | None) -> str | None:
    """Why :class:`FrustumBoxScene` cannot stand in for ``sim``'s scene (``None``: it can).

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> env = ParkourEnv(1, terrain={"num_rows": 1, "num_cols": 1}, num_threads=1, seed=0)
        >>> unsupported_reason(env.sim, exclude_tree=1) is None  # the pool terrain: boxes and the floor
        True
        >>> env = ParkourEnv(1, terrain={"num_rows": 1, "num_cols": 1, "roughness": (0.02, 0.04)}, num_threads=1, seed=0)
        >>> unsupported_reason(env.sim, exclude_tree=1)
        "geom 'terrain_0' is a height field (only boxes and planes are culled)"
    """
    if getattr(sim, "name", None) != "mujoco_batch":
        return f"backend {getattr(sim, 'name', type(sim).__name__)!r} is not mujoco_batch"
    model = sim.model
    fields = getattr(sim, "_fields", {})
    for name in ("body_pos", "body_quat", "geom_rgba", "geom_matid", "geom_type", "geom_bodyid"):
        if name in fields:
            return f"model field {name!r} is set per environment"
    for g in _seen_geoms(model, exclude_tree):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"#{g}"
        if model.body_weldid[model.geom_bodyid[g]] != 0:
            return f"geom {name!r} is on a moving body (only static geoms are culled)"
        if model.geom_type[g] not in (_BOX, _PLANE):
            kind = mujoco.mjtGeom(int(model.geom_type[g])).name.removeprefix("mjGEOM_").lower()
            kind = "a height field" if kind == "hfield" else f"a {kind}"
            return f"geom {name!r} is {kind} (only boxes and planes are culled)"
    return None


class FrustumBoxScene:
    """The planes and, per env, the boxes in its camera's frustum, as a small ``mujoco.batch.Batch`` to cast into.

    Args:
        sim: a ``mujoco_batch`` backend whose seen geoms are boxes and planes on
            static bodies (:func:`unsupported_reason` is ``None``).
        exclude_tree: the body whose tree the rays skip (the camera's robot).
        slots: box slots to start with; the scene grows when a capture needs more.

    Attributes:
        planes, boxes: the model's geom ids the scene copies (every plane, every seen box).
        slots: the box slots of the ray model now.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0)
        >>> scene = FrustumBoxScene(env.sim, exclude_tree=1)
        >>> len(scene.planes), len(scene.boxes) == env.mj_model.ngeom - 14  # the floor; the pool, not the robot
        (1, True)
    """

    def __init__(self, sim, exclude_tree: int | None, *, slots: int = 16):
        reason = unsupported_reason(sim, exclude_tree)
        if reason is not None:
            raise ValueError(f"FrustumBoxScene cannot stand in for this scene: {reason}")
        self.sim = sim
        model = sim.model
        seen = _seen_geoms(model, exclude_tree)
        self.planes = torch.from_numpy(seen[model.geom_type[seen] == _PLANE]).long()
        self.boxes = torch.from_numpy(seen[model.geom_type[seen] == _BOX]).long()
        # static bodies' world poses: the same in every env (no per-env body pose field)
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        bodies = model.geom_bodyid
        self._body_pos = torch.from_numpy(data.xpos[bodies].copy())  # (G, 3) per geom
        self._body_quat = torch.from_numpy(data.xquat[bodies].copy())
        self._geom_body = torch.from_numpy(bodies.astype(np.int64))
        self._model = model
        self.slots = 0
        self._batch = None
        self._grow(min(max(int(slots), 1), len(self.boxes)))  # never more slots than boxes

    # ------------------------------------------------------------------ the ray model
    def _grow(self, slots: int) -> None:
        spec = mujoco.MjSpec()
        for _ in range(len(self.planes)):
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 1.0])
        for _ in range(slots):
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[1.0, 1.0, 1.0])
        model = spec.compile()
        self._batch = mjbatch.Batch(model, self.sim.num_envs, self.sim.num_threads)
        self._slot_fields = {name: torch.from_numpy(self._batch.expand(name)) for name in _SLOT_FIELDS}
        self._batch.expand("geom_sameframe")[:] = int(mujoco.mjtSameFrame.mjSAMEFRAME_NONE)
        self._slot_fields["geom_group"][:, len(self.planes):] = _PARKED
        self.slots = slots

    def _field(self, name: str, env_ids: torch.Tensor | None, geoms: torch.Tensor) -> torch.Tensor:
        """``name`` of ``geoms`` in the envs, (k, g, ...): the per-env copy where the backend has one.

        A ``body_*`` field is read at each geom's body (the randomisation sets the robot's
        ``body_ipos`` per env; a static geom placed in its body's inertial frame follows it).
        """
        if name.startswith("body_"):
            geoms = self._geom_body[geoms]
        fields = getattr(self.sim, "_fields", {})
        if name in fields:
            value = fields[name]
            value = value if env_ids is None else value[env_ids]
            return value[:, geoms]
        value = torch.from_numpy(np.asarray(getattr(self._model, name)))[geoms]
        k = self.sim.num_envs if env_ids is None else env_ids.numel()
        return value.expand(k, *value.shape)

    def world_poses(self, geoms: torch.Tensor, env_ids: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(k, g, 3) world positions and (k, g, 4) quaternions of static ``geoms``, as ``mj_kinematics`` places them."""
        gpos = self._field("geom_pos", env_ids, geoms)
        gquat = self._field("geom_quat", env_ids, geoms)
        gquat = gquat / gquat.norm(dim=-1, keepdim=True)
        same = self._field("geom_sameframe", env_ids, geoms).long()[..., None]
        bpos, bquat = self._body_pos[geoms], self._body_quat[geoms]
        ipos, iquat = self._field("body_ipos", env_ids, geoms), self._field("body_iquat", env_ids, geoms)
        sf = mujoco.mjtSameFrame
        local_pos = torch.where(same == int(sf.mjSAMEFRAME_BODY), torch.zeros_like(gpos),
                                torch.where(same == int(sf.mjSAMEFRAME_INERTIA), ipos, gpos))
        identity = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=gquat.dtype)
        in_inertia = (same == int(sf.mjSAMEFRAME_INERTIA)) | (same == int(sf.mjSAMEFRAME_INERTIAROT))
        in_body = (same == int(sf.mjSAMEFRAME_BODY)) | (same == int(sf.mjSAMEFRAME_BODYROT))
        local_quat = torch.where(in_inertia, iquat, torch.where(in_body, identity, gquat))
        bquat = bquat.expand_as(local_quat)
        return bpos + quat_rotate(bquat, local_pos), quat_multiply(bquat, local_quat)

    # ------------------------------------------------------------------ a capture
    def visible(self, origins: torch.Tensor, camera: torch.Tensor, half_width: torch.Tensor,
                half_height: torch.Tensor, far: float, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """(k, B) whether each box of :attr:`boxes` may meet a ray of each env's image at depth <= ``far``.

        Args:
            origins: (k, 3) the cameras' centres (world).
            camera: (k, 3, 3) camera-to-world rotations, columns forward, left, up.
            half_width, half_height: (k,) tan of the half angles of the image's outer
                pixel edges (a ray is ``forward + a * left + b * up`` with ``|a| <=
                half_width``, ``|b| <= half_height``).
            far: the depth beyond which the image reads ``far``.
            env_ids: the envs (``None``: all).
        """
        if len(self.boxes) == 0:
            return torch.zeros(origins.shape[0], 0, dtype=torch.bool)
        pos, quat = self.world_poses(self.boxes, env_ids)
        size = self._field("geom_size", env_ids, self.boxes)
        corners = pos[:, :, None] + quat_rotate(quat[:, :, None].expand(-1, -1, 8, -1),
                                                _CORNER_SIGNS * size[:, :, None])  # (k, B, 8, 3)
        local = torch.einsum("kbcj,kji->kbci", corners - origins[:, None, None].to(corners), camera.to(corners))
        x, y, z = local.unbind(-1)
        hw, hh = half_width.to(x)[:, None, None], half_height.to(x)[:, None, None]
        outside = ((x < 0).all(-1) | (x > far).all(-1)
                   | (y > hw * x).all(-1) | (-y > hw * x).all(-1)
                   | (z > hh * x).all(-1) | (-z > hh * x).all(-1))
        return ~outside

    def update(self, visible: torch.Tensor, env_ids: torch.Tensor | None = None) -> None:
        """Copy each env's visible boxes (``visible``, (k, B)) into its slots, park the rest."""
        k = visible.shape[0]
        need = int(visible.sum(dim=1).max()) if visible.numel() else 0
        if need > self.slots:
            self._grow(min(len(self.boxes), max(need, 2 * self.slots)))
        geoms = torch.cat((self.planes, self.boxes))
        pos, quat = self.world_poses(geoms, env_ids)
        size = self._field("geom_size", env_ids, geoms)
        rbound = self._field("geom_rbound", env_ids, geoms)
        aabb = self._field("geom_aabb", env_ids, geoms)
        p = len(self.planes)
        # each env's visible boxes first (stable: in model order), then as many others as the
        # slots hold, parked
        order = torch.argsort((~visible).to(torch.int8), dim=1, stable=True)[:, : self.slots]
        shown = torch.gather(visible, 1, order)
        pick = torch.cat((torch.arange(p).expand(k, p), p + order), dim=1)  # (k, p + slots) into geoms
        rows = torch.arange(k)[:, None]
        ids = slice(None) if env_ids is None else env_ids
        f = self._slot_fields
        f["geom_pos"][ids] = pos[rows, pick]
        f["geom_quat"][ids] = quat[rows, pick]
        f["geom_size"][ids] = size[rows, pick]
        f["geom_rbound"][ids] = rbound[rows, pick]
        f["geom_aabb"][ids] = aabb[rows, pick]
        group = torch.full((k, p + self.slots), _SHOWN, dtype=f["geom_group"].dtype)
        group[:, p:] = torch.where(shown, _SHOWN, _PARKED)
        f["geom_group"][ids] = group

    def cast(self, origins: torch.Tensor, directions: torch.Tensor, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """(k, R) ``mj_ray`` distances of the rays (as :meth:`SimBackend.cast_rays`) against the scene of the last :meth:`update`."""
        return batch_ray_distances(self._batch, origins, directions, _RAY_MASK, env_ids)
