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
import torch


class SimBackend(abc.ABC):
    """A batch of simulations of one MuJoCo model, seen as torch tensors.

    Subclasses set ``model``, ``num_envs`` and the state tensors in ``__init__``.
    """

    #: The name :func:`parkour_torchrl.envs.backends.make_backend` knows it by.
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

    def _check_sizes(self, num_envs: int, per_env_fields: Sequence[str]) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(per_env_fields, str):
            raise ValueError(f"per_env_fields must be a sequence of field names, got the string {per_env_fields!r}")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, device={self.device}, dtype={self.dtype})"
