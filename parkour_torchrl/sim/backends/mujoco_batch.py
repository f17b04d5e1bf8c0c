"""The :class:`SimBackend` over ``mujoco.batch`` (CPU threads, GIL released while stepping)."""

from __future__ import annotations

import warnings
from typing import Sequence

import mujoco
import numpy as np
import torch
from mujoco import batch as mjbatch

from parkour_torchrl.sim.backends.base import SimBackend


def _as_tensor(array: np.ndarray) -> torch.Tensor:
    """Zero-copy torch view of a batch array (outputs are flagged read-only by numpy)."""
    with warnings.catch_warnings():
        # torch warns that the array is not writable; we never write outputs.
        warnings.simplefilter("ignore", UserWarning)
        return torch.from_numpy(array)


def _ids(env_ids: torch.Tensor) -> np.ndarray:
    return env_ids.to(device="cpu", dtype=torch.int32).numpy()


def batch_ray_distances(batch: "mjbatch.Batch", origins: torch.Tensor, directions: torch.Tensor,
                        geomgroup: np.ndarray, env_ids: torch.Tensor | None = None) -> torch.Tensor:
    """(k, R) ``mj_ray`` distances of ``batch``'s simulations ``env_ids`` (all: None), static geoms included."""
    ids = None if env_ids is None else _ids(env_ids)
    pnt = origins.detach().to(device="cpu", dtype=torch.float64).numpy()
    vec = directions.detach().to(device="cpu", dtype=torch.float64).numpy()
    try:
        dist, _ = batch.ray(pnt, vec, geomgroup=geomgroup, flg_static=True, ids=ids)
    except mjbatch.SimulationError as error:
        raise RuntimeError(f"ray casting failed in simulations {list(error.ids)}: {error}") from None
    return torch.from_numpy(dist)


class MujocoBatchBackend(SimBackend):
    """``num_envs`` simulations of ``model`` in one :class:`mujoco.batch.Batch`.

    Every tensor is a zero-copy view of the batch's own arrays, so reading the state
    after :meth:`step` costs no copy and writing ``ctrl`` is the next step's input.

    Args:
        model: the compiled model (robot + one tile's terrain pool).
        num_envs: number of simulations.
        per_env_fields: MjModel fields to give every simulation its own copy of now;
            :meth:`model_field` expands any other settable field on first use.
        num_threads: C threads stepping them (0: all CPUs).

    Examples:
        >>> import torch
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> from parkour_torchrl.sim.backends.mujoco_batch import MujocoBatchBackend
        >>> sim = MujocoBatchBackend(build_go2_model(), num_envs=4, num_threads=1)
        >>> sim.forward(torch.arange(4))
        >>> diverged = sim.step(4)
        >>> sim.qpos.shape, diverged.tolist()
        (torch.Size([4, 19]), [False, False, False, False])
    """

    name = "mujoco_batch"

    def __init__(self, model: mujoco.MjModel, num_envs: int, *, per_env_fields: Sequence[str] = (), num_threads: int = 0):
        self._check_sizes(num_envs, per_env_fields)
        if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 0:
            raise ValueError(f"num_threads must be an integer >= 0, got {num_threads!r}")
        self.model = model
        self.num_envs = num_envs
        self._batch = mjbatch.Batch(model, num_envs, num_threads)
        self.qpos = _as_tensor(self._batch.bind("qpos"))
        self.qvel = _as_tensor(self._batch.bind("qvel"))
        self.ctrl = _as_tensor(self._batch.bind("ctrl"))
        self.actuator_force = _as_tensor(self._batch.bind("actuator_force"))
        self.sensordata = _as_tensor(self._batch.bind("sensordata"))
        self.geom_xpos = _as_tensor(self._batch.bind("geom_xpos"))
        # MuJoCo warnings (bad qacc/qvel/ctrl, ...) count per simulation; a rise means
        # MuJoCo reset or zeroed that simulation mid-call, i.e. it diverged.
        self._warnings = self._batch.warning[:, :, 1]
        self._warning_total = self._warnings.sum(axis=1)
        self._fields: dict[str, torch.Tensor] = {}
        # The default integration state (mjSTATE_INTEGRATION: time, qpos0, zero
        # velocities, warm start, controls, applied forces, ...) of a freshly reset
        # simulation; ``Batch.state`` is the simulations' own storage of that state.
        self._batch.reset(np.zeros(1, dtype=np.int32), stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._default_state = self._batch.state[0].copy()
        for name in per_env_fields:
            self.model_field(name)

    @property
    def num_threads(self) -> int:
        return self._batch.nthread

    def step(self, nstep: int) -> torch.Tensor:
        failed = np.zeros(self.num_envs, dtype=bool)
        try:
            self._batch.step(nstep=nstep)
        except mjbatch.SimulationError as error:
            # The failed simulations kept their pre-call state; the others stepped.
            failed[error.ids] = True
        total = self._warnings.sum(axis=1)
        failed |= total != self._warning_total
        self._warning_total = total
        # One numpy pass over the contiguous state rows: torch's isfinite on the strided
        # qpos/qvel views measured ~100x slower here.
        failed |= ~np.isfinite(self._batch.state).all(axis=1)
        return torch.from_numpy(failed)

    def reset(self, env_ids: torch.Tensor) -> None:
        # Why not Batch.reset: right after a step it costs ~80 us a simulation (mj_resetData
        # clears all of mjData; measured 0.47 ms for 6 of 256 sims), while everything a
        # later forward() and step() read is the integration state, which one row copy
        # restores. The derived quantities (contacts, sensors, ...) stay stale until the
        # next forward() or step() recomputes them.
        ids = _ids(env_ids)
        self._batch.state[ids] = self._default_state
        self._warning_total[ids] = self._warnings[ids].sum(axis=1)

    def forward(self, env_ids: torch.Tensor) -> None:
        ids = _ids(env_ids)
        try:
            self._batch.forward(ids)
        except mjbatch.SimulationError:
            pass  # reported by the next step's warnings / non-finite state
        self._warning_total[ids] = self._warnings[ids].sum(axis=1)

    def model_field(self, name: str) -> torch.Tensor:
        if name not in self._fields:
            try:
                self._fields[name] = torch.from_numpy(self._batch.expand(name))
            except ValueError as error:
                raise ValueError(f"model field {name!r} cannot be set per environment: {error}") from None
        return self._fields[name]

    def refresh_constants(self, env_ids: torch.Tensor) -> None:
        self._batch.set_const(_ids(env_ids))

    def has_model_field(self, name: str) -> bool:
        return hasattr(self.model, name)

    def env_model(self, env_id: int) -> mujoco.MjModel:
        return self._batch.get_model(int(env_id))

    def cast_rays(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        *,
        exclude_tree: int | None = None,
        env_ids: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """:meth:`SimBackend.cast_rays` by ``Batch.ray``: all simulations in one call on the C threads.

        ``Batch.ray`` runs ``mj_kinematics`` per simulation from its state and leaves
        the state and the bound outputs (``geom_xpos``, ``sensordata``, ...) as they
        were; its docstring warns that a persistent simulation's next step then
        "starts afresh rather than continuing", which here changes nothing:
        ``tests/sensors`` checks that a rollout with casts between steps is bitwise the
        rollout without. Measured faster than ``mj_multiRay`` per simulation on a
        thread pool, which also needs a per-simulation model copy and kinematics
        (2026-12-17, 64 simulations x 19,200 rays, 2 busy cores). The first call that
        excludes a tree gives the simulations their own ``geom_group`` (see
        :meth:`SimBackend._ray_groups`).
        """
        return batch_ray_distances(self._batch, origins, directions, self._ray_mask(exclude_tree), env_ids)

    def _ray_mask(self, exclude_tree: int | None) -> np.ndarray:
        cache = self.__dict__.setdefault("_ray_masks", {})
        if exclude_tree not in cache:
            mask, group, geoms = self._ray_groups(exclude_tree)
            if group is not None:
                self.model_field("geom_group")[:, torch.from_numpy(geoms)] = group
            cache[exclude_tree] = np.asarray(mask, dtype=np.uint8)
        return cache[exclude_tree]
