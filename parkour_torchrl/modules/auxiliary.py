"""How an actor declares auxiliary losses (and recorded noise) to the losses that train it.

The one interface, read by :class:`~parkour_torchrl.objectives.MoEPPOLoss` (and the
:class:`~parkour_torchrl.objectives.TeacherPPOLoss` built on it) and
:class:`~parkour_torchrl.objectives.DAggerLoss`: a TensorDict module anywhere inside the
policy may carry

- ``aux_loss_keys``: a mapping ``name -> entry``. Each call of the module writes, at
  ``entry``, that call's auxiliary loss (a scalar over the whole batch, already weighted,
  with its graph) broadcast to the batch shape (``loss.expand(batch_shape)``), so that
  ``.mean()`` recovers the scalar and its gradient. The losses add ``loss_<name>`` (the
  mean of the entry in their own forward pass) to their output, so it reaches the total
  loss that :func:`~parkour_torchrl.objectives.total_loss` sums;
- ``replay_keys`` (optional): entries the module writes at collection that record its
  randomness, and a ``replay_noise`` flag. The PPO loss keeps these entries in its
  minibatches and sets the flag while it re-runs the policy, during which the module
  reads them back instead of drawing anew (so the importance ratio of a fresh batch is 1).

:class:`~parkour_torchrl.modules.MoEActor` is the first user: ``aux_loss_keys = {"moe_aux":
("moe", "aux_loss")}`` (so the losses write ``loss_moe_aux``) and ``replay_keys =
[("moe", "noise")]``. An actor given to :class:`~parkour_torchrl.modules.TeacherModel` as a
plain network declares its losses with ``aux_loss_names`` instead (see
:class:`NetworkActor`): the model's wrapper turns them into ``aux_loss_keys``.

Examples:
    >>> from parkour_torchrl.modules import make_actor
    >>> aux_loss_keys(make_actor("moe")), aux_loss_keys(make_actor("mlp_small"))
    ({'moe_aux': ('moe', 'aux_loss')}, {})
    >>> replay_keys(make_actor("moe"))
    [('moe', 'noise')]
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from parkour_torchrl._attributes import set_attribute
from parkour_torchrl.errors import ConfigError

__all__ = [
    "AUX_LOSS_ROOT",
    "AuxiliaryLosses",
    "NetworkActor",
    "aux_loss_keys",
    "aux_loss_terms",
    "replay_keys",
    "total_aux_loss",
    "replay_recorded_noise",
]

# Where NetworkActor writes the losses its network declares: (AUX_LOSS_ROOT, name).
AUX_LOSS_ROOT: str = "aux_loss"


@runtime_checkable
class AuxiliaryLosses(Protocol):
    """A module that declares auxiliary losses: ``aux_loss_keys`` maps a name to the entry it writes."""

    aux_loss_keys: Mapping[str, NestedKey]


def aux_loss_keys(module: nn.Module) -> dict[str, NestedKey]:
    """Every auxiliary loss declared inside ``module`` (itself included): ``name -> entry``.

    Args:
        module: a policy, an actor, or anything containing them.

    Raises:
        ConfigError: two modules declare the same name, or the same entry (the later
            module would overwrite the earlier one's loss: give the MoE layers
            different ``prefix`` values).
    """
    declared: dict[str, NestedKey] = {}
    owner: dict[str, nn.Module] = {}
    for sub in module.modules():
        for name, key in dict(getattr(sub, "aux_loss_keys", None) or {}).items():
            if name in declared and declared[name] != key:
                raise ConfigError(
                    f"auxiliary loss {name!r} is declared for two entries, {declared[name]!r} and {key!r}; "
                    "names must be unique within a policy"
                )
            if name in declared and owner[name] is not sub:
                raise ConfigError(
                    f"auxiliary loss {name!r} at {key!r} is written by two modules ({type(owner[name]).__name__} and "
                    f"{type(sub).__name__}): the second overwrites the first; give them different prefixes"
                )
            clash = [other for other, k in declared.items() if k == key and other != name]
            if clash:
                raise ConfigError(f"auxiliary losses {clash[0]!r} and {name!r} are declared at the same entry {key!r}")
            declared[name] = key
            owner[name] = sub
    return declared


def total_aux_loss(tensordict: TensorDictBase, module: nn.Module | Mapping[str, NestedKey]) -> torch.Tensor:
    """The sum of the auxiliary losses that ``module`` declares, read from its output ``tensordict``.

    For a pipeline with several MoE layers that wants one term (the PPO loss keeps them
    apart by name instead: ``loss_<name>``).

    Args:
        tensordict: the module's output.
        module: the module (its declarations are read with :func:`aux_loss_keys`), or
            the declarations themselves.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({("a", "aux_loss"): torch.full((3,), 0.5), ("b", "aux_loss"): torch.full((3,), 0.25)}, [3])
        >>> total_aux_loss(td, {"a_aux": ("a", "aux_loss"), "b_aux": ("b", "aux_loss")})
        tensor(0.7500)
    """
    declared = aux_loss_keys(module) if isinstance(module, nn.Module) else dict(module)
    terms = list(aux_loss_terms(tensordict, declared).values())
    if not terms:
        return torch.zeros((), device=tensordict.device)
    return torch.stack(terms).sum()


def aux_loss_terms(tensordict: TensorDictBase, declared: Mapping[str, NestedKey]) -> dict[str, torch.Tensor]:
    """``{"loss_<name>": mean of the entry}`` for each declared loss, read from a policy's output.

    Raises:
        KeyError: an entry is missing from ``tensordict`` (the module declared it but did not write it).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({("moe", "aux_loss"): torch.full((3,), 0.5)}, [3])
        >>> aux_loss_terms(td, {"moe_aux": ("moe", "aux_loss")})
        {'loss_moe_aux': tensor(0.5000)}
    """
    terms = {}
    for name, key in declared.items():
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(f"auxiliary loss {name!r} is declared at {key!r}, but the policy's output has no such entry")
        terms[f"loss_{name}"] = value.mean()
    return terms


def _replaying_modules(module: nn.Module) -> list[nn.Module]:
    return [sub for sub in module.modules() if getattr(sub, "replay_keys", None)]


def replay_keys(module: nn.Module) -> list[NestedKey]:
    """The entries recorded at collection that the modules inside ``module`` replay (see the module docs)."""
    keys: list[NestedKey] = []
    for sub in _replaying_modules(module):
        keys.extend(k for k in sub.replay_keys if k not in keys)
    return keys


@contextlib.contextmanager
def replay_recorded_noise(module: nn.Module, enabled: bool = True) -> Iterator[nn.Module]:
    """Within the block, every module inside ``module`` that declares ``replay_keys`` replays them.

    A module without any is left as it is (the block does nothing): a loss can enter it
    whatever its actor. :func:`~parkour_torchrl.modules.replay_routing_noise` is the
    MoE-only form, which refuses a module without a MoE.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from parkour_torchrl.modules import make_actor
        >>> actor = make_actor("moe")
        >>> td = actor(TensorDict({"actor_input": torch.randn(2, 591)}, [2]))
        >>> with replay_recorded_noise(actor):
        ...     torch.equal(actor(td.clone())["loc"], td["loc"])
        True
    """
    with set_attribute(_replaying_modules(module), "replay_noise", enabled):
        yield module


class NetworkActor(TensorDictModuleBase):
    """A tensor-in network as the actor of a policy, with the auxiliary losses it declares.

    The network maps the actor input ``(*batch, in_features)`` to the action mean
    ``(*batch, actions)``. A network with auxiliary losses declares their names in an
    attribute ``aux_loss_names`` (a sequence of str) and returns ``(loc, loss_1, ...,
    loss_n)`` in that order, each loss a scalar over the whole batch, already weighted.
    This module writes ``loc`` at ``out_keys[0]`` and each loss, broadcast to the batch
    shape, at ``("aux_loss", name)``, and declares those entries in ``aux_loss_keys``,
    the interface the losses read.

    Args:
        net: the network.
        in_keys: entries read and concatenated along the last dim, in order.
        out_keys: one key, for the action mean.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> class Net(torch.nn.Module):
        ...     aux_loss_names = ("l2",)
        ...     def __init__(self):
        ...         super().__init__()
        ...         self.linear = torch.nn.Linear(591, 12)
        ...     def forward(self, x):
        ...         loc = self.linear(x)
        ...         return loc, 1e-3 * loc.square().mean()
        >>> actor = NetworkActor(Net())
        >>> actor.aux_loss_keys
        {'l2': ('aux_loss', 'l2')}
        >>> td = actor(TensorDict({"actor_input": torch.randn(4, 591)}, [4]))
        >>> td["loc"].shape, td["aux_loss", "l2"].shape
        (torch.Size([4, 12]), torch.Size([4]))
    """

    def __init__(
        self,
        net: nn.Module,
        in_keys: Sequence[NestedKey] = ("actor_input",),
        out_keys: Sequence[NestedKey] = ("loc",),
    ) -> None:
        super().__init__()
        if isinstance(net, TensorDictModuleBase):
            raise ConfigError(
                f"the actor must be a network (tensor in, action mean out), got the TensorDict module "
                f"{type(net).__name__}; pass its network: the model wires it to its own keys"
            )
        names = getattr(net, "aux_loss_names", ())
        if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
            raise ConfigError(f"{type(net).__name__}.aux_loss_names must be a sequence of names, got {names!r}")
        if len(set(names)) != len(names):
            raise ConfigError(f"{type(net).__name__}.aux_loss_names repeats a name: {list(names)}")
        in_keys, out_keys = list(in_keys), list(out_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one key")
        if len(out_keys) != 1:
            raise ValueError(f"out_keys must be one key (the action mean), got {out_keys}")
        self.net = net
        self.aux_loss_names: tuple[str, ...] = tuple(names)
        self.aux_loss_keys: dict[str, NestedKey] = {name: (AUX_LOSS_ROOT, name) for name in self.aux_loss_names}
        self.in_keys = in_keys
        self.out_keys = [*out_keys, *self.aux_loss_keys.values()]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pieces = [tensordict.get(key) for key in self.in_keys]
        x = pieces[0] if len(pieces) == 1 else torch.cat(pieces, dim=-1)
        out = self.net(x)
        if self.aux_loss_names:
            if not isinstance(out, (tuple, list)) or len(out) != 1 + len(self.aux_loss_names):
                raise ValueError(
                    f"{type(self.net).__name__} declares aux_loss_names={list(self.aux_loss_names)}, so it must "
                    f"return (loc, {', '.join(self.aux_loss_names)}); got {type(out).__name__}"
                    + (f" of length {len(out)}" if isinstance(out, (tuple, list)) else "")
                )
            loc, losses = out[0], out[1:]
        elif isinstance(out, torch.Tensor):
            loc, losses = out, ()
        else:
            raise ValueError(
                f"{type(self.net).__name__} returned a {type(out).__name__}; a network without aux_loss_names "
                "returns the action mean tensor"
            )
        tensordict.set(self.out_keys[0], loc)
        batch_shape = x.shape[:-1]
        for key, loss in zip(self.aux_loss_keys.values(), losses):
            if loss.numel() != 1:
                raise ValueError(f"auxiliary loss {key[-1]!r} must be a scalar, got shape {tuple(loss.shape)}")
            tensordict.set(key, loss.reshape(()).expand(batch_shape))
        return tensordict

    def with_keys(self, in_keys: Sequence[NestedKey], out_keys: Sequence[NestedKey]) -> NetworkActor:
        """A new actor over a deep copy of the network, reading ``in_keys`` and writing ``out_keys``."""
        import copy

        return NetworkActor(copy.deepcopy(self.net), in_keys=in_keys, out_keys=out_keys)
