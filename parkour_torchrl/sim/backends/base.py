"""The simulator interface the env is written against.

A backend steps ``num_envs`` copies of one compiled MuJoCo model and exposes their
state and the per-environment model parameters as torch tensors of shape
``(num_envs, ...)`` on the backend's :attr:`SimBackend.device`, in its
:attr:`SimBackend.dtype` (float64 for ``mujoco.batch``, float32 for mujoco-warp).
Observations, rewards, terminations, the terrain's tile writes and the randomisation
only read and write these tensors, so a backend on another simulator core plugs in by
implementing this class, with no change to them; nothing outside a backend touches
the simulator object underneath.

Conventions every backend follows:

* ``qpos``, ``qvel`` and ``ctrl`` are live, writable views of the state: a write is the
  state the next :meth:`SimBackend.step` starts from.
* ``actuator_force``, ``sensordata`` and ``geom_xpos`` are outputs of the last call, as
  ``mj_step`` leaves them: computed at the start of the last substep.
* :meth:`SimBackend.model_field` gives a writable per-environment copy of an MjModel
  field named in ``per_env_fields`` at construction (a GPU backend allocates them
  then); after writing fields that ``mj_setConst`` reads (body masses and COMs) call
  :meth:`SimBackend.refresh_constants` for the environments written.
* A field that only one simulator core has (``bvh_aabb``, MuJoCo's own midphase
  bounding volumes) is written only where :meth:`SimBackend.has_model_field` says so.
"""

from __future__ import annotations

import abc
from typing import Sequence

import mujoco
import numpy as np
import torch


class SimBackend(abc.ABC):
    """A batch of simulations of one MuJoCo model, seen as torch tensors.

    Subclasses set ``model``, ``num_envs`` and the state tensors in ``__init__``.
    """

    #: The name :func:`parkour_torchrl.sim.backends.make_backend` knows it by.
    name: str = ""

    model: mujoco.MjModel
    num_envs: int
    qpos: torch.Tensor  # (n, nq) writable state
    qvel: torch.Tensor  # (n, nv) writable state
    ctrl: torch.Tensor  # (n, nu) writable state
    actuator_force: torch.Tensor  # (n, nu) read-only output
    sensordata: torch.Tensor  # (n, nsensordata) read-only output
    geom_xpos: torch.Tensor  # (n, ngeom, 3) read-only output

    @property
    def device(self) -> torch.device:
        """Where the state and model tensors live."""
        return self.qpos.device

    @property
    def dtype(self) -> torch.dtype:
        """The floating-point type of the state (the simulator's precision)."""
        return self.qpos.dtype

    @abc.abstractmethod
    def step(self, nstep: int) -> torch.Tensor:
        """Advance every environment by ``nstep`` physics substeps.

        Returns:
            A bool tensor (num_envs,) on :attr:`device`: environments whose simulation
            failed or diverged in this call (a MuJoCo error, a warning such as a bad
            qacc that made MuJoCo reset it, a contact or constraint buffer overflow, or
            a non-finite state). Their state is meaningless until they are reset; the
            others are unaffected.
        """

    @abc.abstractmethod
    def reset(self, env_ids: torch.Tensor) -> None:
        """Reset the state of ``env_ids`` (sorted long tensor) to the model's defaults, without forward."""

    @abc.abstractmethod
    def forward(self, env_ids: torch.Tensor) -> None:
        """Recompute the derived outputs of ``env_ids`` at their current state (mj_forward).

        A backend may recompute the other environments' outputs too (at their own,
        unchanged state); it never changes their state.
        """

    @abc.abstractmethod
    def model_field(self, name: str) -> torch.Tensor:
        """Writable per-environment values (num_envs, ...) of the MjModel field ``name``.

        Raises:
            ValueError: if the field cannot be set per environment by this backend.
        """

    def has_model_field(self, name: str) -> bool:
        """Whether this backend's simulator has the model field ``name`` at all."""
        return True

    @abc.abstractmethod
    def refresh_constants(self, env_ids: torch.Tensor) -> None:
        """Recompute the constants derived from masses/inertias (mj_setConst) for ``env_ids``."""

    @abc.abstractmethod
    def env_model(self, env_id: int) -> mujoco.MjModel:
        """A standalone :class:`mujoco.MjModel` of environment ``env_id``: the shared model with
        that environment's per-environment fields and derived constants (for rendering,
        ray casts or export of one environment)."""

    def cast_rays(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        *,
        exclude_tree: int | None = None,
        env_ids: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Distances along world-frame rays to the first geom each one hits, per environment.

        Every environment's rays are intersected with that environment's own geoms
        (its tile's pool geometry included) at their poses of the current state, as
        ``mj_ray`` does, without changing the state or the outputs listed in the
        module's conventions: a trajectory is the same with or without ray casts
        between steps. Geoms that MuJoCo's rays skip (fully transparent ones) are
        skipped here too.

        Args:
            origins: (k, R, 3) or (k, 1, 3) ray origins (m, world frame), one row per
                environment of ``env_ids``.
            directions: (k, R, 3) ray directions (world frame), not necessarily unit.
            exclude_tree: a body whose geoms, and those of every body below it, no ray
                hits (the robot's root body: a sensor mounted on the robot never sees
                the robot); ``None`` excludes nothing.
            env_ids: the environments (sorted long tensor), ``None`` for all.

        Returns:
            (k, R) in :attr:`dtype` on :attr:`device`: per ray the ``t >= 0`` at which
            ``origin + t * direction`` first meets a geom (the distance in metres for a
            unit direction), -1 where it meets none; MuJoCo's ``mj_ray`` convention,
            which both simulator cores follow for every geom type.

        Raises:
            NotImplementedError: a backend that cannot cast rays.
        """
        raise NotImplementedError(f"backend {self.name or type(self).__name__!r} does not cast rays")

    def _ray_groups(self, exclude_tree: int | None) -> tuple[list[int], int | None, np.ndarray]:
        """How rays skip the geoms of ``exclude_tree``: by geom group, MuJoCo's ray filter.

        Returns ``(mask, group, geoms)``: the (mjNGROUP,) include mask of the group of
        every other geom, and, when the tree's geoms share a group with some other
        geom, the free group to move them to (``None`` when they need not move) and
        which geoms those are. Geom groups only select what rays see and what a
        renderer shows; collisions never read them, so moving a geom changes no
        physics. A free group visible by default (1 or 2) is preferred, so that a
        render of :meth:`env_model` still shows the robot.
        """
        model = self.model
        every = np.ones(mujoco.mjNGROUP, dtype=np.uint8)
        if exclude_tree is None:
            return every.tolist(), None, np.zeros(0, dtype=np.int64)
        if isinstance(exclude_tree, bool) or not isinstance(exclude_tree, (int, np.integer)) or not 0 < exclude_tree < model.nbody:
            raise ValueError(f"exclude_tree must be a body id in [1, {model.nbody}) or None, got {exclude_tree!r}")
        in_tree = np.zeros(model.nbody, dtype=bool)
        in_tree[exclude_tree] = True
        for body in range(exclude_tree + 1, model.nbody):  # MuJoCo numbers a parent before its children
            in_tree[body] = in_tree[model.body_parentid[body]]
        tree_geoms = np.flatnonzero(in_tree[model.geom_bodyid])
        groups = np.clip(model.geom_group, 0, mujoco.mjNGROUP - 1)
        others = set(groups[~in_tree[model.geom_bodyid]].tolist())
        mine = set(groups[tree_geoms].tolist())
        if not mine & others:
            mask = every.copy()
            mask[sorted(mine)] = 0
            return mask.tolist(), None, tree_geoms
        free = [g for g in (1, 2, 3, 4, 5, 0) if g not in others]
        if not free:
            raise ValueError(f"exclude_tree={exclude_tree}: every geom group is used outside that body's tree, "
                             "so rays cannot skip it; leave one of the groups 0-5 to the robot")
        mask = every.copy()
        mask[free[0]] = 0
        return mask.tolist(), free[0], tree_geoms

    def _check_sizes(self, num_envs: int, per_env_fields: Sequence[str]) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(per_env_fields, str):
            raise ValueError(f"per_env_fields must be a sequence of field names, got the string {per_env_fields!r}")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, device={self.device}, dtype={self.dtype})"
