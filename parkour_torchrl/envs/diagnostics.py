"""ParkourEnv's opt-in diagnostics: the simulator's per-step quantities that evaluation reads, as output keys.

With ``ParkourEnv(..., diagnostics=True)`` (or ``env.diagnostics = True`` between
steps) every reset and step output holds a ``"diagnostics"`` sub-tensordict, declared
in the observation spec; off (the default) the key is neither in the spec nor in the
outputs, and a step computes nothing for it. The entries, batch ``[num_envs]``, in the
simulator's precision (float64 for MuJoCo):

* ``"qpos"`` (nq,): the generalised positions (free base, then the joints);
* ``"base_pos"`` (3,): the base's world position;
* ``"foot_pos"`` (4, 3): the foot spheres' centres, world (``go2.LEGS`` order);
* ``"foot_contact"`` (4,) bool: this step's raw contact (force above
  ``go2.FOOT_CONTACT_THRESHOLD_N``);
* ``"foot_contact_filtered"`` (4,) bool: EP's filtered contact (now or at the previous
  step), what the policy observes before any noise transform;
* ``"feet_on_edge"`` (4,) bool: each foot over an edge cell of the terrain
  (``TerrainGrid.edge_at``, what the ``feet_edge`` term reads);
* ``"goal_index"`` (1,) long: the active goal (``NUM_GOALS`` once all are passed).

A reset without a forward of the simulation (a robot spawned in the air) has no foot
positions or contact forces yet: there the derived entries (``foot_pos``, the contacts,
``feet_on_edge``) are zero.

Because they are keys of the env's output, an evaluation loop reads them from the
step's tensordict and needs no handle on the simulator: they cross a ``ParallelEnv``
like any observation.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from parkour_torchrl.envs.observations import foot_contact
from parkour_torchrl.errors import ConfigError

__all__ = ["DIAGNOSTICS_KEY", "DIAGNOSTIC_ENTRIES", "diagnostics_spec", "diagnostics_tensordict", "reset_diagnostics",
           "switch_diagnostics"]

#: The output key of the diagnostics sub-tensordict.
DIAGNOSTICS_KEY = "diagnostics"
#: Its entries (the module docstring says what each holds).
DIAGNOSTIC_ENTRIES: tuple[str, ...] = ("qpos", "base_pos", "foot_pos", "foot_contact", "foot_contact_filtered",
                                       "feet_on_edge", "goal_index")


def diagnostics_spec(batch_size: torch.Size, nq: int, dtype: torch.dtype, device: torch.device | None) -> Composite:
    """The ``"diagnostics"`` entry of the observation spec.

    Examples:
        >>> spec = diagnostics_spec(torch.Size([2]), 19, torch.float64, None)
        >>> spec["foot_pos"].shape, spec["foot_contact"].dtype
        (torch.Size([2, 4, 3]), torch.bool)
    """
    n = tuple(batch_size)

    def flags() -> Bounded:
        return Bounded(0, 1, shape=(*n, 4), dtype=torch.bool, device=device)

    return Composite(
        {
            "qpos": Unbounded(shape=(*n, nq), dtype=dtype, device=device),
            "base_pos": Unbounded(shape=(*n, 3), dtype=dtype, device=device),
            "foot_pos": Unbounded(shape=(*n, 4, 3), dtype=dtype, device=device),
            "foot_contact": flags(),
            "foot_contact_filtered": flags(),
            "feet_on_edge": flags(),
            "goal_index": Unbounded(shape=(*n, 1), dtype=torch.long, device=device),
        },
        shape=n,
        device=device,
    )


def diagnostics_tensordict(qpos: torch.Tensor, base_pos: torch.Tensor, foot_pos: torch.Tensor,
                           foot_contact: torch.Tensor, foot_contact_filtered: torch.Tensor,
                           feet_on_edge: torch.Tensor, goal_index: torch.Tensor) -> TensorDict:
    """The ``"diagnostics"`` entries of one output, each a copy (the env's buffers change at the next step).

    Examples:
        >>> z = torch.zeros(2, 4, dtype=torch.bool)
        >>> td = diagnostics_tensordict(torch.zeros(2, 19), torch.zeros(2, 3), torch.zeros(2, 4, 3), z, z, z,
        ...                             torch.zeros(2, dtype=torch.long))
        >>> td["goal_index"].shape
        torch.Size([2, 1])
    """
    n = qpos.shape[0]
    return TensorDict(
        {
            "qpos": qpos.clone(),
            "base_pos": base_pos.clone(),
            "foot_pos": foot_pos.clone(),
            "foot_contact": foot_contact.clone(),
            "foot_contact_filtered": foot_contact_filtered.clone(),
            "feet_on_edge": feet_on_edge.clone(),
            "goal_index": goal_index.reshape(n, 1).clone(),
        },
        batch_size=[n],
        device=qpos.device,
    )


def switch_diagnostics(env: EnvBase, enabled: bool, nq: int, dtype: torch.dtype) -> None:
    """Adds the ``"diagnostics"`` entry to ``env``'s observation spec (``enabled``) or removes it; what
    ``ParkourEnv.diagnostics = enabled`` does.

    A locked spec is unlocked for the change and locked again; ``env``'s own spec cache
    is emptied. A ``TransformedEnv`` around the env caches its specs: call its
    ``empty_cache()`` after switching (:func:`parkour_torchrl.eval.rollout.diagnostics_on`
    does both).

    Raises:
        ConfigError: ``enabled`` is not a bool.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0, diagnostics=True)
        >>> env.reset()["diagnostics", "base_pos"].shape, "diagnostics" in env.observation_spec.keys()
        (torch.Size([2, 3]), True)
        >>> env.diagnostics = False
        >>> "diagnostics" in env.reset().keys(), "diagnostics" in env.observation_spec.keys()
        (False, False)
    """
    if not isinstance(enabled, bool):
        raise ConfigError(f"diagnostics must be true or false, got {enabled!r}")
    locked = env.is_spec_locked
    if locked:
        env.set_spec_lock_(False)
    try:
        if enabled:
            env.observation_spec[DIAGNOSTICS_KEY] = diagnostics_spec(env.batch_size, nq, dtype, env.device)
        else:
            del env.observation_spec[DIAGNOSTICS_KEY]
    finally:
        if locked:
            env.set_spec_lock_(True)
    env.empty_cache()


def reset_diagnostics(reader: Any, sim: Any, terrain: Any, episode: Any, forwarded: bool) -> TensorDict:
    """The ``"diagnostics"`` entries of a reset's output, read from the simulator (``reader``: the env's
    :class:`~parkour_torchrl.envs.state.StateReader`).

    ``forwarded``: whether the reset ran a forward of the simulation; without one the
    simulator has no foot positions or forces yet, and the derived entries are zeros.
    """
    state = reader.read(sim, derived=forwarded)
    contact = foot_contact(state.foot_force, episode.last_contact.new_zeros(sim.num_envs, 4))[0]
    on_edge = terrain.edge_at(state.foot_pos[..., :2].float()) & forwarded
    return diagnostics_tensordict(sim.qpos, state.base_pos, state.foot_pos, contact, contact, on_edge,
                                  episode.goal_index)
