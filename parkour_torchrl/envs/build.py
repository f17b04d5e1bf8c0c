"""What a :class:`~parkour_torchrl.envs.parkour_env.ParkourEnv` is built from: its terrain, MuJoCo model and simulator.

Also the two process-level settings it runs under: a fresh seed from the OS and the
torch intra-op thread count of its steps.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator, Mapping

import mujoco
import torch

from parkour_torchrl.envs.randomization import RandomizationWriter
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots.go2_model import go2_spec
from parkour_torchrl.sim.backends import SimBackend, make_backend
from parkour_torchrl.terrain import TILE_FIELDS, TerrainConfig, TerrainGrid

#: The MjModel fields every simulation holds its own copy of: its tile's pool geometry
#: and the randomised physics.
PER_ENV_FIELDS: tuple[str, ...] = TILE_FIELDS + RandomizationWriter.FIELDS


def fresh_seed() -> int:
    """A seed from OS entropy."""
    # not torch's global RNG: ParallelEnv workers are fresh processes whose global RNG
    # starts from the same default seed
    return int.from_bytes(os.urandom(8), "little") >> 1


@contextlib.contextmanager
def torch_threads(num: int | None) -> Iterator[None]:
    """Run the block with ``num`` intra-op torch threads, restoring the caller's count.

    The env's tensor ops are tiny (num_envs x 12 or so): intra-op parallelism only adds
    synchronisation, and with the simulation threads and other processes on the same
    few cores a parallel region can cost milliseconds (measured: a 256-env step spent
    ~90 ms outside the physics with 2 torch threads, ~30 ms with 1).
    """
    if num is None:
        yield
        return
    previous = torch.get_num_threads()
    if previous == num:
        yield
        return
    torch.set_num_threads(num)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def compose_model(terrain: TerrainGrid, robot_mjcf: str | None = None) -> mujoco.MjModel:
    """The MuJoCo model a :class:`ParkourEnv` steps: the Go2 and one tile's pool of ``terrain``.

    Build a backend over it to pass one to ``ParkourEnv(backend=...)`` yourself.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.sim.backends import make_backend
        >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6), seed=0)
        >>> sim = make_backend("mujoco_batch", compose_model(grid), 4, per_env_fields=PER_ENV_FIELDS, num_threads=1)
        >>> env = ParkourEnv(4, terrain=grid, backend=sim, seed=0)
        >>> env.sim is sim
        True
    """
    spec = go2_spec(robot_mjcf)
    terrain.add_to_spec(spec)
    return spec.compile()


def make_terrain(terrain: TerrainGrid | Mapping, seed: int) -> TerrainGrid:
    """``terrain`` as a :class:`TerrainGrid`: itself, or built from ``ParkourEnvConfig.terrain``'s dict
    (already checked and normalised there: every TerrainConfig field, sequences as tuples) and ``seed``."""
    if isinstance(terrain, TerrainGrid):
        return terrain
    cfg = dict(terrain)
    terrain_seed = cfg.pop("seed", seed)
    try:
        config = TerrainConfig(**cfg)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"terrain: {error}") from None
    return TerrainGrid(config, seed=int(terrain_seed))


def make_sim(terrain: TerrainGrid, backend: str | SimBackend, num_envs: int, *, robot_mjcf: str | None,
             num_threads: int, device: torch.device | None, nconmax: int | None = None,
             njmax: int | None = None) -> SimBackend:
    """The simulator of ``num_envs`` envs over :func:`compose_model`: a backend by name, or one given (checked).

    Raises:
        ConfigError: for a backend instance of another size or model, or a backend's bad setting.
    """
    if isinstance(backend, SimBackend):
        if backend.num_envs != num_envs:
            raise ConfigError(f"backend holds {backend.num_envs} simulations; num_envs is {num_envs}")
        try:
            terrain.pool_ids(backend.model)
            for name in PER_ENV_FIELDS:
                if backend.has_model_field(name):
                    backend.model_field(name)
        except ValueError as error:
            raise ConfigError(f"backend instance: {error} (build it over compose_model(terrain) "
                              f"with per_env_fields=PER_ENV_FIELDS)") from None
        return backend
    model = compose_model(terrain, robot_mjcf)
    sim_device = None if backend == "mujoco_batch" else device
    buffers = {} if backend == "mujoco_batch" else {"nconmax": nconmax, "njmax": njmax}
    try:
        return make_backend(backend, model, num_envs, per_env_fields=PER_ENV_FIELDS, num_threads=num_threads,
                            device=sim_device, **buffers)
    except ValueError as error:
        raise ConfigError(str(error)) from None
