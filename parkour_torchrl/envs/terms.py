"""What reward and termination terms share: a function of a context, its parameters, and the inputs it declares.

A term is ``func(ctx, **params)`` (:class:`Term`). What a term reads beyond its
context it declares in ``inputs``: a name and a :data:`ContextInput`, a function of
the env (seen through the narrow :class:`EnvView`) and the state read after the
physics, that the env evaluates once per step for every term declaring that name and
hands to the context (``ctx.input(name)``, :class:`TermContext`).
:mod:`.rewards` and :mod:`.terminations` build their terms and contexts on these.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Protocol

import torch

from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.terrain import TerrainGrid


class EnvView(Protocol):
    """The part of the env a term's declared input may read (``ParkourEnv`` is one).

    Attributes:
        num_envs: the batch size ``n``.
        dt: the policy step (s).
        device: where the env's outputs live.
        terrain: the env's :class:`~parkour_torchrl.terrain.TerrainGrid` (batched
            ``height_at`` / ``edge_at`` look-ups).
    """

    num_envs: int
    dt: float
    device: torch.device | None
    terrain: TerrainGrid


#: What a term's ``inputs`` map a name to: computed by the env from itself and the state
#: read after the physics, every step, before the terms run.
ContextInput = Callable[[EnvView, RobotState], torch.Tensor]


def check_inputs(owner: str, inputs: Any) -> dict[str, ContextInput]:
    """``inputs`` as a dict of name -> :data:`ContextInput`.

    Raises:
        ConfigError: naming ``owner``, for anything else.

    Examples:
        >>> check_inputs("RewardTerm", {"height": lambda env, state: state.base_pos[:, 2]}).keys()
        dict_keys(['height'])
        >>> check_inputs("RewardTerm", {"height": 0.3})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: RewardTerm.inputs must be a dict of name -> function (env, state) -> tensor, got {'height': 0.3}
    """
    if not isinstance(inputs, Mapping) or not all(isinstance(k, str) and callable(v) for k, v in inputs.items()):
        raise ConfigError(f"{owner}.inputs must be a dict of name -> function (env, state) -> tensor, got {inputs!r}")
    return dict(inputs)


class Term:
    """The part of a term dataclass its kinds share: ``func(ctx, **params)`` and the checks of those fields.

    Subclasses are frozen dataclasses with ``func``, ``params`` and ``inputs`` fields that
    call :meth:`_check_term` in their ``__post_init__``.
    """

    func: Callable[..., torch.Tensor]
    params: Mapping[str, Any]
    inputs: Mapping[str, ContextInput]

    def _check_term(self, context: str) -> None:
        owner = type(self).__name__
        if not callable(self.func):
            raise ConfigError(f"{owner}.func must be a function of a {context}, got {self.func!r}")
        if not isinstance(self.params, Mapping):
            raise ConfigError(f"{owner}.params must be a dict of keyword arguments, got {self.params!r}")
        object.__setattr__(self, "params", dict(self.params))
        object.__setattr__(self, "inputs", check_inputs(owner, self.inputs))

    def __call__(self, ctx: "TermContext") -> torch.Tensor:
        """The term's value on ``ctx``, (n,)."""
        return self.func(ctx, **self.params)


def context_inputs(*term_sets: Mapping[str, Term]) -> dict[str, ContextInput]:
    """The union of the ``inputs`` that the terms of ``term_sets`` declare, one function per name.

    Raises:
        ConfigError: when two terms declare different functions under one name.

    Examples:
        >>> from parkour_torchrl.envs.rewards import RewardTerm
        >>> height = lambda env, state: state.base_pos[:, 2]
        >>> term = RewardTerm(lambda ctx: ctx.input("height"), 1.0, inputs={"height": height})
        >>> list(context_inputs({"tall": term}))
        ['height']
    """
    out: dict[str, ContextInput] = {}
    for terms in term_sets:
        for term_name, term in terms.items():
            for name, fn in term.inputs.items():
                if out.setdefault(name, fn) is not fn:
                    raise ConfigError(f"term {term_name!r} declares input {name!r} with another function than an "
                                      f"earlier term: one function per input name")
    return out


class TermContext:
    """A term context's ``input(name)``: the values of the inputs its env's terms declared, held in ``extras``."""

    extras: Mapping[str, torch.Tensor]

    def input(self, name: str) -> torch.Tensor:
        """The value of the declared input ``name`` (the ``inputs`` of the :class:`Term` s).

        Raises:
            KeyError: naming the input, when no term of the env declared it.
        """
        try:
            return self.extras[name]
        except KeyError:
            raise KeyError(f"context input {name!r} is not computed: declare it in the term's inputs "
                           f"(RewardTerm/TerminationTerm(..., inputs={{{name!r}: fn}})); "
                           f"computed: {sorted(self.extras)}") from None
