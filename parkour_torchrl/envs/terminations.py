"""Termination terms: EP's episode ends (``legged_robot.py``, ``LeggedRobot.check_termination``), one function each.

A term is a :class:`TerminationTerm`: a function of a :class:`TerminationContext` (plus
its ``params``) returning (n,) bool, and whether it is a time-out. The env ORs the
failure terms into ``terminated`` (with a diverged simulation) and the time-out terms
into ``truncated`` (where not terminated). :func:`ep_termination_terms` is the default
set: roll and pitch beyond their limits and the base fallen below its tile's ground
(EP's ``roll_cut_off``, ``pitch_cut_off``, ``height_cutoff``: failures), the time-out
and the last goal passed (``time_out_buf``, ``reach_goal_cutoff``: truncations).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import torch

from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.envs.terms import ContextInput, Term, TermContext
from parkour_torchrl.errors import ConfigError

MAX_ROLL: float = 1.5
MAX_PITCH: float = 1.5
MIN_BASE_HEIGHT: float = -0.25  # m, relative to the tile's ground origin


@dataclass
class TerminationContext(TermContext):
    """What the termination terms read, batched over ``n`` environments.

    Attributes:
        state: the robot state after the step.
        spawn: (n, 3) the episode's spawn point (its z is the tile's ground origin).
        episode_step: (n,) long, policy steps of the episode including this one.
        max_episode_steps: the time-out, in policy steps.
        goals_passed: (n,) bool, the env has just passed its last goal.
        extras: the values of the terms' declared ``inputs``, by name (read with :meth:`input`).
    """

    state: RobotState
    spawn: torch.Tensor
    episode_step: torch.Tensor
    max_episode_steps: int
    goals_passed: torch.Tensor
    extras: Mapping[str, torch.Tensor] = field(default_factory=dict)


@dataclass(frozen=True)
class TerminationTerm(Term):
    """One way an episode ends: ``func(ctx, **params)``, (n,) bool.

    Args:
        func: ``(ctx: TerminationContext, **params) -> (n,)`` bool tensor. Free of
            data-dependent Python control flow (``compile_step_math`` traces it).
        params: keyword arguments of ``func``.
        time_out: ``True``: the episode is cut short, a truncation (the value function
            bootstraps); ``False``: a failure, ``terminated``.
        inputs: values ``func`` reads from ``ctx.input(name)``: name -> ``(env, state) ->
            (n, ...)`` tensor, evaluated by the env after the physics of every step.

    Examples:
        >>> term = TerminationTerm(roll_exceeded, params={"limit": 1.0})
        >>> term.time_out, term.params
        (False, {'limit': 1.0})
    """

    func: Callable[..., torch.Tensor]
    params: Mapping[str, Any] = field(default_factory=dict)
    time_out: bool = False
    inputs: Mapping[str, ContextInput] = field(default_factory=dict)

    def __post_init__(self):
        self._check_term("TerminationContext")
        if not isinstance(self.time_out, bool):
            raise ConfigError(f"TerminationTerm.time_out must be a bool, got {self.time_out!r}")

    def with_params(self, **params: Any) -> "TerminationTerm":
        """The same term with ``params`` updated."""
        return dataclasses.replace(self, params={**self.params, **params})


def roll_exceeded(ctx: TerminationContext, limit: float = MAX_ROLL) -> torch.Tensor:
    """|roll| > limit."""
    return ctx.state.roll.abs() > limit


def pitch_exceeded(ctx: TerminationContext, limit: float = MAX_PITCH) -> torch.Tensor:
    """|pitch| > limit."""
    return ctx.state.pitch.abs() > limit


def fell_below_terrain(ctx: TerminationContext, margin: float = MIN_BASE_HEIGHT) -> torch.Tensor:
    """The base is more than ``-margin`` below the tile's ground origin (fell into a gap or off).

    Examples:
        >>> import torch
        >>> from types import SimpleNamespace
        >>> s = SimpleNamespace(base_pos=torch.tensor([[0.0, 0.0, 0.3], [0.0, 0.0, -0.3]]))
        >>> ctx = TerminationContext(s, torch.zeros(2, 3), torch.zeros(2, dtype=torch.long), 10, torch.zeros(2, dtype=torch.bool))
        >>> fell_below_terrain(ctx).tolist()
        [False, True]
    """
    return ctx.state.base_pos[:, 2] - ctx.spawn[:, 2] < margin


def time_out(ctx: TerminationContext) -> torch.Tensor:
    """The episode has run ``max_episode_steps`` policy steps (a truncation)."""
    return ctx.episode_step >= ctx.max_episode_steps


def all_goals_passed(ctx: TerminationContext) -> torch.Tensor:
    """The env has just passed its last goal (EP ``reach_goal_cutoff``, a truncation)."""
    return ctx.goals_passed


def ep_termination_terms(max_roll: float = MAX_ROLL, max_pitch: float = MAX_PITCH,
                         min_base_height: float = MIN_BASE_HEIGHT) -> dict[str, TerminationTerm]:
    """EP's terminations with these limits: the env's default set (its ``max_roll`` etc. fill them).

    Examples:
        >>> list(ep_termination_terms())
        ['roll_exceeded', 'pitch_exceeded', 'fell_below_terrain', 'time_out', 'all_goals_passed']
    """
    return {
        "roll_exceeded": TerminationTerm(roll_exceeded, {"limit": float(max_roll)}),
        "pitch_exceeded": TerminationTerm(pitch_exceeded, {"limit": float(max_pitch)}),
        "fell_below_terrain": TerminationTerm(fell_below_terrain, {"margin": float(min_base_height)}),
        "time_out": TerminationTerm(time_out, time_out=True),
        "all_goals_passed": TerminationTerm(all_goals_passed, time_out=True),
    }


#: EP's terminations with the default limits.
EP_TERMINATION_TERMS: dict[str, TerminationTerm] = ep_termination_terms()


def resolve_termination_terms(overrides: Mapping[str, "TerminationTerm | None"] | None = None,
                              base: Mapping[str, TerminationTerm] = EP_TERMINATION_TERMS) -> dict[str, TerminationTerm]:
    """The terms an env checks: ``base`` with ``overrides`` (a term replaces or adds, ``None`` drops), in order.

    Raises:
        ConfigError: naming the entry, for a value that is neither.

    Examples:
        >>> list(resolve_termination_terms({"time_out": None, "flipped": TerminationTerm(roll_exceeded)}))[-2:]
        ['all_goals_passed', 'flipped']
    """
    terms = dict(base)
    if overrides is None:
        return terms
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"terminations must be a dict of name -> TerminationTerm or None, got {type(overrides).__name__}")
    for name, value in overrides.items():
        if value is None:
            terms.pop(name, None)
        elif isinstance(value, TerminationTerm) and isinstance(name, str):
            terms[name] = value
        else:
            raise ConfigError(f"terminations.{name} must be a TerminationTerm or None, got {value!r}")
    return terms


def termination_flags(ctx: TerminationContext, terms: "tuple[TerminationTerm, ...]") -> tuple[torch.Tensor, torch.Tensor]:
    """``(failed, timed_out)``: the OR of the failure terms and of the time-out terms, each (n,) bool.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.envs.state import RobotState
        >>> upside_down = torch.tensor([[0.0, 1.0, 0.0, 0.0]])  # 180 deg about x
        >>> s = RobotState.from_base(torch.tensor([[0, 0, 0.3]]), upside_down, torch.zeros(1, 3), torch.zeros(1, 3),
        ...     torch.zeros(1, 12), torch.zeros(1, 12), torch.zeros(1, 12), torch.zeros(1, 4, 3),
        ...     torch.zeros(1, 4, 3), torch.zeros(1, 9, 3))
        >>> ctx = TerminationContext(s, torch.zeros(1, 3), torch.tensor([3]), 10, torch.zeros(1, dtype=torch.bool))
        >>> [flag.tolist() for flag in termination_flags(ctx, tuple(EP_TERMINATION_TERMS.values()))]
        [[True], [False]]
    """
    failed = timed_out = None  # no zero-filled start: the default set costs the ORs it had as one function
    for term in terms:
        value = term(ctx)
        if term.time_out:
            timed_out = value if timed_out is None else timed_out | value
        else:
            failed = value if failed is None else failed | value
    if failed is None or timed_out is None:  # a set without failures or without time-outs
        none = torch.zeros_like(ctx.goals_passed, dtype=torch.bool)
        failed, timed_out = (none if failed is None else failed), (none if timed_out is None else timed_out)
    return failed, timed_out
