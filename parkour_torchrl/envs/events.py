"""Event terms: what the env does to its envs on a clock (command resampling, pushes), as mjlab's interval events.

An :class:`EventTerm` is ``func(ctx, **params)`` (an :class:`EventContext`: the
simulator, the :class:`~parkour_torchrl.envs.episode.EpisodeState`, the step's
generator) run every ``interval_s``. On the env's global clock (``per_env=False``, EP's
pushes: ``common_step_counter % push_interval == 0``) it runs for every env at once on
the due steps; on each env's episode clock (``per_env=True``, EP's command resampling:
``episode_length_buf % resampling_time == 0``) it runs every step with ``ctx.due``, the
(n,) mask of the envs due, so that which envs are due needs no host sync. ``when`` says
where in the step it runs: ``"post_physics"`` before the step's math (what this step's
rewards and observation see, e.g. the command), ``"post_step"`` after the observation
(acting on the next step's physics, e.g. a push). :func:`default_event_terms` builds the
env's two from its config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import torch

from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.terms import Term
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.utils.config import positive_number, require

#: Where in a step an event runs.
WHEN = ("post_physics", "post_step")


@dataclass
class EventContext:
    """What an event term may change, batched over ``n`` envs.

    Attributes:
        sim: the simulator backend (its state is writable: ``sim.qvel`` and the like).
        indices: the model's :class:`~parkour_torchrl.robots.go2_model.Go2Indices`.
        episode: the env's :class:`~parkour_torchrl.envs.episode.EpisodeState` (assign its
            fields to change them).
        generator: the generator of the draws made every step (on the simulator's device).
        due: (n,) bool, the envs whose episode clock is due (``per_env`` terms); None for
            a term on the global clock, which runs only when due.
    """

    sim: SimBackend
    indices: Go2Indices
    episode: EpisodeState
    generator: torch.Generator
    due: torch.Tensor | None = None


@dataclass(frozen=True)
class EventTerm(Term):
    """One event: ``func(ctx: EventContext, **params)`` every ``interval_s``.

    Args:
        func: changes ``ctx.sim`` or ``ctx.episode`` in place; returns nothing.
        interval_s: the period (s), rounded to whole policy steps (at least one).
        per_env: count on each env's episode clock (``ctx.due`` the envs due) rather than
            the env's global step.
        when: ``"post_physics"`` (before the step's math) or ``"post_step"`` (after its
            observation).
        params: keyword arguments of ``func``.

    Examples:
        >>> term = EventTerm(push_base, interval_s=8.0, params={"vel_xy": 0.5})
        >>> term.interval_steps(0.02), term.when
        (400, 'post_step')
        >>> EventTerm(push_base, interval_s=1.0, when="later")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: EventTerm.when must be one of ('post_physics', 'post_step'), got 'later'
    """

    func: Callable[..., None]
    interval_s: float
    per_env: bool = False
    when: str = "post_step"
    params: Mapping[str, Any] = field(default_factory=dict)
    inputs: Mapping[str, Any] = field(default_factory=dict, init=False)

    def __post_init__(self):
        self._check_term("EventContext")
        require("EventTerm.interval_s", self.interval_s, positive_number)
        if not isinstance(self.per_env, bool):
            raise ConfigError(f"EventTerm.per_env must be a bool, got {self.per_env!r}")
        if self.when not in WHEN:
            raise ConfigError(f"EventTerm.when must be one of {WHEN}, got {self.when!r}")

    def interval_steps(self, dt: float) -> int:
        """The period in policy steps of ``dt`` seconds."""
        return max(1, int(round(self.interval_s / dt)))


def resample_command(ctx: EventContext, low: float, high: float) -> None:
    """Draw a new forward-velocity command u[low, high] for the due envs (EP's ``_resample_commands``).

    Every env draws every step (the draws of the envs not due are dropped), so the
    stream of the generator does not depend on which envs are due.
    """
    command = ctx.episode.command_vel
    draw = torch.rand(command.shape[0], generator=ctx.generator, device=command.device, dtype=command.dtype)
    ctx.episode.command_vel = torch.where(ctx.due, draw * (high - low) + low, command)


def push_base(ctx: EventContext, vel_xy: float) -> None:
    """Set every base's xy velocity to u[-vel_xy, vel_xy] (EP's ``_push_robots``)."""
    qvel, base = ctx.sim.qvel, ctx.indices.base_qvel
    push = 2 * torch.rand(qvel.shape[0], 2, generator=ctx.generator, device=qvel.device, dtype=qvel.dtype) - 1
    qvel[:, base : base + 2] = push * vel_xy


def default_event_terms(command_resample_s: float | None, randomization) -> dict[str, EventTerm]:
    """The env's events from its config: ``command`` (``command_resample_s``, the
    ``randomization.command_vel`` range) and ``push`` (``randomization.push_interval_s``,
    ``push_vel_xy``); a period of None leaves its term out.

    Examples:
        >>> from parkour_torchrl.envs.randomization import Randomization
        >>> sorted(default_event_terms(None, Randomization()))
        ['push']
    """
    terms = {}
    if command_resample_s is not None:
        low, high = randomization.command_vel
        terms["command"] = EventTerm(resample_command, command_resample_s, per_env=True, when="post_physics",
                                     params={"low": low, "high": high})
    if randomization.push_interval_s is not None:
        terms["push"] = EventTerm(push_base, randomization.push_interval_s, params={"vel_xy": randomization.push_vel_xy})
    return terms


class EventSchedule:
    """The event terms of one env with their periods in steps, run where each belongs in a step.

    Args:
        terms: name -> :class:`EventTerm`, run in this order within a ``when``.
        dt: the policy step (s).
    """

    def __init__(self, terms: Mapping[str, EventTerm], dt: float):
        for name, term in terms.items():
            if not isinstance(term, EventTerm):
                raise ConfigError(f"event_terms[{name!r}] must be an EventTerm, got {term!r}")
        self.terms = dict(terms)
        self._by_when = {when: [(term, term.interval_steps(dt)) for term in self.terms.values() if term.when == when]
                         for when in WHEN}

    def run(self, when: str, ctx: EventContext, global_step: int) -> None:
        """Run the terms of ``when`` that are due at ``global_step`` (all ``per_env`` terms, with their mask)."""
        for term, steps in self._by_when[when]:
            if term.per_env:
                ctx.due = ctx.episode.episode_step % steps == 0
                term(ctx)
            elif global_step % steps == 0:
                ctx.due = None
                term(ctx)
