"""The simulator interface the env is written against.

A backend steps ``num_envs`` copies of one compiled MuJoCo model and exposes their
state and the per-environment model parameters as torch tensors of shape
``(num_envs, ...)``. Observations, rewards and terminations only read these tensors,
so a backend on another simulator core (e.g. mujoco-warp on a GPU) plugs in by
implementing this class, with no change to them.

Conventions every backend follows:

* ``qpos``, ``qvel`` and ``ctrl`` are live, writable views of the state: a write is the
  state the next :meth:`SimBackend.step` starts from.
* ``actuator_force``, ``sensordata`` and ``geom_xpos`` are outputs of the last call, as
  ``mj_step`` leaves them: computed at the start of the last substep.
* :meth:`SimBackend.model_field` gives a writable per-environment copy of an MjModel
  field; after writing fields that ``mj_setConst`` reads (body masses and COMs) call
  :meth:`SimBackend.refresh_constants` for the environments written.
"""

from __future__ import annotations

import abc

import mujoco
import torch


class SimBackend(abc.ABC):
    """A batch of simulations of one MuJoCo model, seen as torch tensors.

    Subclasses set ``model``, ``num_envs`` and the state tensors in ``__init__``.
    """

    model: mujoco.MjModel
    num_envs: int
    qpos: torch.Tensor  # (n, nq) float64, writable state
    qvel: torch.Tensor  # (n, nv) float64, writable state
    ctrl: torch.Tensor  # (n, nu) float64, writable state
    actuator_force: torch.Tensor  # (n, nu) float64, read-only output
    sensordata: torch.Tensor  # (n, nsensordata) float64, read-only output
    geom_xpos: torch.Tensor  # (n, ngeom, 3) float64, read-only output

    @abc.abstractmethod
    def step(self, nstep: int) -> torch.Tensor:
        """Advance every environment by ``nstep`` physics substeps.

        Returns:
            A bool tensor (num_envs,): environments whose simulation failed or
            diverged in this call (a MuJoCo error, a warning such as a bad qacc that
            made MuJoCo reset it, or a non-finite state). Their state is meaningless
            until they are reset; the others are unaffected.
        """

    @abc.abstractmethod
    def reset(self, env_ids: torch.Tensor) -> None:
        """Reset the state of ``env_ids`` (sorted long tensor) to the model's defaults, without forward."""

    @abc.abstractmethod
    def forward(self, env_ids: torch.Tensor) -> None:
        """Recompute the derived outputs of ``env_ids`` at their current state (mj_forward)."""

    @abc.abstractmethod
    def model_field(self, name: str) -> torch.Tensor:
        """Writable per-environment values (num_envs, ...) of the MjModel field ``name``."""

    @abc.abstractmethod
    def refresh_constants(self, env_ids: torch.Tensor) -> None:
        """Recompute the constants derived from masses/inertias (mj_setConst) for ``env_ids``."""

    @property
    @abc.abstractmethod
    def native(self) -> object:
        """The simulator object underneath (e.g. a :class:`mujoco.batch.Batch`), for tile writers."""
