"""Simulator backends behind :class:`SimBackend`, chosen by name or passed as an instance.

================  ==========================================================
name              simulator
================  ==========================================================
``mujoco_batch``  ``mujoco.batch`` (MuJoCo C, CPU threads, float64)
``mujoco_warp``   mujoco-warp (CUDA or CPU, float32; the ``gpu`` extra)
================  ==========================================================
"""

from __future__ import annotations

from typing import Any, Sequence

import mujoco
import torch

from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.sim.backends.mujoco_batch import MujocoBatchBackend

#: The names :func:`make_backend` accepts.
BACKENDS: tuple[str, ...] = ("mujoco_batch", "mujoco_warp")


def make_backend(
    name: str,
    model: mujoco.MjModel,
    num_envs: int,
    *,
    per_env_fields: Sequence[str] = (),
    num_threads: int = 0,
    device: torch.device | str | None = None,
    **options: Any,
) -> SimBackend:
    """Build the backend called ``name`` over ``num_envs`` copies of ``model``.

    Args:
        name: one of :data:`BACKENDS`.
        model: the compiled MuJoCo model.
        num_envs: number of simulations.
        per_env_fields: MjModel fields every simulation holds its own copy of.
        num_threads: CPU threads (``mujoco_batch``; 0: all CPUs).
        device: where the simulation runs (``mujoco_warp``: ``cpu`` or ``cuda``;
            ``mujoco_batch`` runs on the CPU only).
        **options: passed to the backend's constructor (e.g. ``nconmax`` for mujoco-warp).

    Raises:
        ValueError: an unknown name, or a device the backend cannot run on.

    Examples:
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> sim = make_backend("mujoco_batch", build_go2_model(), 2, num_threads=1)
        >>> sim.name, sim.dtype
        ('mujoco_batch', torch.float64)
    """
    if name == "mujoco_batch":
        if device is not None and torch.device(device).type != "cpu":
            raise ValueError(f"backend 'mujoco_batch' runs on the CPU only, got device {device!r}; "
                             "use backend='mujoco_warp' for CUDA")
        return MujocoBatchBackend(model, num_envs, per_env_fields=per_env_fields, num_threads=num_threads, **options)
    if name == "mujoco_warp":
        from parkour_torchrl.sim.backends.mujoco_warp import MujocoWarpBackend

        return MujocoWarpBackend(model, num_envs, per_env_fields=per_env_fields, device=device, **options)
    raise ValueError(f"backend must be one of {BACKENDS} or a SimBackend instance, got {name!r}")


def __getattr__(name: str):
    # mujoco-warp is an optional dependency: import its backend only when asked for
    if name == "MujocoWarpBackend":
        from parkour_torchrl.sim.backends.mujoco_warp import MujocoWarpBackend

        return MujocoWarpBackend
    raise AttributeError(name)


__all__ = ["SimBackend", "MujocoBatchBackend", "MujocoWarpBackend", "BACKENDS", "make_backend"]
