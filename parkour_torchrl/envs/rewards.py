"""Reward terms of paper Table III, one small named function each, and the term type that names them.

A term is a :class:`RewardTerm`: a function of a :class:`RewardContext` (plus its
``params``) returning an unscaled (n,) value, and its weight. The env computes the
terms of a name -> term mapping (:data:`PAPER_REWARD_TERMS` by default; the env's
``rewards`` argument sets a weight, drops a term with ``None`` or adds a
:class:`RewardTerm` of your own), multiplies each by its weight and by the policy dt
(as EP's ``LeggedRobot.compute_reward`` does), sums them and clips the total at 0 (EP's
``only_positive_rewards``). The per-term values it returns are the scaled ones, so that
they add up to the total before clipping, and the env hands them out as
``("reward_terms", name)``.

A term that reads something the context lacks declares it in ``inputs``: a name and a
function ``(env, state) -> (n,) tensor`` that the env evaluates after the physics of
every step; the term reads the value as ``ctx.input(name)``.

Terms outside Table III (:data:`OPTIONAL_REWARD_TERMS`), off unless a config gives
them a weight, for the CPU preset's experiments rather than the paper:

=================  ===================================================  =================================
term               value                                                params (default)
=================  ===================================================  =================================
``alive``          1 per step (Isaac Lab ``is_alive``)                  -
``feet_air_time``  sum over landing feet of (air time - threshold);     ``threshold`` (0.5 s, legged_gym
                   0 while the command is at most 0.1 m/s (legged_gym   and Isaac Lab)
                   ``_reward_feet_air_time``)
=================  ===================================================  =================================

A config sets a term's params with the dict spelling of :func:`resolve_reward_terms`:
``rewards: {feet_air_time: {weight: 1.0, params: {threshold: 0.25}}}`` (on a recipe's
command line ``+env.rewards.feet_air_time.weight=1.0 +env.rewards.feet_air_time.params.threshold=0.25``).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import torch

from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.envs.terms import ContextInput, Term, TermContext

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2
from parkour_torchrl.sim.ops import index_as_slice, squared_norm, wrap_to_pi
from parkour_torchrl.utils.config import finite_number, non_negative_number, require

@dataclass
class RewardContext(TermContext):
    """What the reward terms read, batched over ``n`` environments.

    Attributes:
        state: the robot state after the step.
        action: (n, 12) this step's action (after clipping).
        last_action: (n, 12) the previous action.
        last_joint_vel: (n, 12) joint velocities one policy step earlier.
        last_joint_torque: (n, 12) joint torques one policy step earlier.
        dt: the policy step (s).
        default_joint_pos: (12,).
        is_flat: (n,) bool, whether the env's tile is a flat "walking" tile.
        command_vel: (n,) forward-velocity command.
        goal_pos: (n, 3) the current goal.
        target_yaw: (n,) world yaw towards the current goal.
        contact_filtered: (n, 4) bool filtered foot contact.
        feet_on_edge: (n, 4) bool, the foot stands on an edge cell of the terrain.
        terrain_level: (n,) long, the env's terrain row.
        feet_edge_min_level: feet_edge applies only above this row (EP: 3 of 10; :func:`feet_edge_min_level`).
        feet_air_time: (n, 4) seconds each foot has been off the ground before this step
            (EpisodeState.feet_air_time); the env advances it only while a ``feet_air_time``
            term is computed, else it stays 0. ``None``: not given (a context built by hand).
        extras: the values of the terms' declared ``inputs``, by name (read with :meth:`input`).
    """

    state: RobotState
    action: torch.Tensor
    last_action: torch.Tensor
    last_joint_vel: torch.Tensor
    last_joint_torque: torch.Tensor
    dt: float
    default_joint_pos: torch.Tensor
    is_flat: torch.Tensor
    command_vel: torch.Tensor
    goal_pos: torch.Tensor
    target_yaw: torch.Tensor
    contact_filtered: torch.Tensor
    feet_on_edge: torch.Tensor
    terrain_level: torch.Tensor
    feet_edge_min_level: int = 3
    extras: Mapping[str, torch.Tensor] = field(default_factory=dict)
    feet_air_time: torch.Tensor | None = None


@dataclass(frozen=True)
class RewardTerm(Term):
    """One reward term: ``weight * func(ctx, **params)``, scaled by the policy dt.

    Args:
        func: ``(ctx: RewardContext, **params) -> (n,)`` tensor, the unscaled value.
            Free of data-dependent Python control flow, so that ``compile_step_math``
            can trace it.
        weight: the coefficient (paper Table III's column), a finite number.
        params: keyword arguments of ``func``.
        inputs: values ``func`` reads from ``ctx.input(name)`` that the context does not
            carry: name -> ``(env, state) -> (n, ...)`` tensor, evaluated by the env after
            the physics of every step (terrain look-ups and the like belong here).

    Examples:
        >>> import torch
        >>> term = RewardTerm(lambda ctx, target: -(ctx.state.base_pos[:, 2] - target).square(), -1.0,
        ...                   params={"target": 0.3})
        >>> term.weight, term.with_weight(2.0).weight
        (-1.0, 2.0)
    """

    func: Callable[..., torch.Tensor]
    weight: float
    params: Mapping[str, Any] = field(default_factory=dict)
    inputs: Mapping[str, ContextInput] = field(default_factory=dict)

    def __post_init__(self):
        self._check_term("RewardContext")
        object.__setattr__(self, "weight", float(require("RewardTerm.weight", self.weight, finite_number)))
        for name, rule in _PARAM_RULES.get(self.func, {}).items():
            if name in self.params:  # a built-in's params, checked where the term is made, not at its first step
                require(f"rewards.{self.func.__name__}.params.{name}", self.params[name], rule)

    def with_weight(self, weight: float) -> "RewardTerm":
        """The same term with another weight."""
        return dataclasses.replace(self, weight=weight)


def tracking_goal_vel(ctx: RewardContext) -> torch.Tensor:
    """min(<v_xy, unit vector to goal>, v_cmd) / v_cmd (world frame)."""
    rel = ctx.goal_pos[:, :2] - ctx.state.base_pos[:, :2]
    direction = rel / (rel.norm(dim=-1, keepdim=True) + 1e-5)
    along = (direction * ctx.state.base_lin_vel_world[:, :2]).sum(-1)
    return torch.minimum(along, ctx.command_vel) / (ctx.command_vel + 1e-5)


def tracking_yaw(ctx: RewardContext) -> torch.Tensor:
    """exp(-|psi_goal - psi|), the yaw error wrapped to [-pi, pi)."""
    return torch.exp(-wrap_to_pi(ctx.target_yaw - ctx.state.yaw).abs())


def lin_vel_z(ctx: RewardContext) -> torch.Tensor:
    """v_z^2 (base frame), halved on parkour (non-flat) tiles."""
    value = ctx.state.base_lin_vel[:, 2].square()
    return torch.where(ctx.is_flat, value, 0.5 * value)


def ang_vel_xy(ctx: RewardContext) -> torch.Tensor:
    """w_x^2 + w_y^2 (base frame)."""
    return ctx.state.base_ang_vel[:, :2].square().sum(-1)


def orientation(ctx: RewardContext) -> torch.Tensor:
    """g_x^2 + g_y^2 of the projected gravity, on flat tiles only."""
    value = ctx.state.projected_gravity[:, :2].square().sum(-1)
    return torch.where(ctx.is_flat, value, torch.zeros_like(value))


def dof_acc(ctx: RewardContext) -> torch.Tensor:
    """sum(((qd_t - qd_{t-1}) / dt)^2)."""
    return ((ctx.state.joint_vel - ctx.last_joint_vel) / ctx.dt).square().sum(-1)


def collision(ctx: RewardContext) -> torch.Tensor:
    """Number of base/thigh/calf bodies with a contact force above 0.1 N."""
    threshold = go2.COLLISION_FORCE_THRESHOLD_N**2  # squared: no sqrt per body
    return (squared_norm(ctx.state.collision_force) > threshold).sum(-1).to(ctx.state.base_pos.dtype)


def action_rate(ctx: RewardContext) -> torch.Tensor:
    """||a_t - a_{t-1}||_2."""
    return (ctx.action - ctx.last_action).to(ctx.state.base_pos.dtype).norm(dim=-1)


def delta_torques(ctx: RewardContext) -> torch.Tensor:
    """sum((tau_t - tau_{t-1})^2)."""
    return (ctx.state.joint_torque - ctx.last_joint_torque).square().sum(-1)


def torques(ctx: RewardContext) -> torch.Tensor:
    """sum(tau^2)."""
    return ctx.state.joint_torque.square().sum(-1)


_HIPS = index_as_slice(go2.HIP_JOINT_IDS) or list(go2.HIP_JOINT_IDS)  # a view when the hips are evenly spaced


def hip_pos(ctx: RewardContext) -> torch.Tensor:
    """sum over the hip joints of (q - q_default)^2."""
    return (ctx.state.joint_pos[:, _HIPS] - ctx.default_joint_pos[_HIPS]).square().sum(-1)


def dof_error(ctx: RewardContext) -> torch.Tensor:
    """sum((q - q_default)^2)."""
    return (ctx.state.joint_pos - ctx.default_joint_pos).square().sum(-1)


def feet_stumble(ctx: RewardContext) -> torch.Tensor:
    """1 if any foot has |f_xy| > 4 |f_z| (it hits a vertical surface), else 0."""
    force = ctx.state.foot_force
    return (squared_norm(force[..., :2]) > 16.0 * force[..., 2].square()).any(-1).to(force.dtype)


def feet_edge(ctx: RewardContext) -> torch.Tensor:
    """Number of feet in contact standing on an edge cell, above ``feet_edge_min_level``."""
    count = (ctx.contact_filtered & ctx.feet_on_edge).sum(-1).to(ctx.state.base_pos.dtype)
    return torch.where(ctx.terrain_level > ctx.feet_edge_min_level, count, torch.zeros_like(count))


def feet_edge_min_level(min_difficulty: float, num_rows: int) -> int:
    """The row index ``feet_edge`` must exceed so that it applies from ``min_difficulty`` up.

    A row's difficulty is ``row / (num_rows - 1)`` (EP ``Terrain.curiculum``). EP gates the
    term by ``terrain_levels > 3`` on 10 rows; the same difficulty on another grid is this.

    Examples:
        >>> feet_edge_min_level(4 / 9, 10), feet_edge_min_level(4 / 9, 4), feet_edge_min_level(0.0, 4)
        (3, 1, -1)
    """
    if num_rows <= 1:
        return -1 if min_difficulty <= 0.0 else 0
    return math.ceil(min_difficulty * (num_rows - 1) - 1e-9) - 1


def alive(ctx: RewardContext) -> torch.Tensor:
    """1 on every step (Isaac Lab's ``is_alive``): staying up is worth its weight per second."""
    return torch.ones_like(ctx.command_vel, dtype=ctx.state.base_pos.dtype)


def feet_air_time(ctx: RewardContext, threshold: float = 0.5) -> torch.Tensor:
    """Sum over the feet landing this step of (air time - ``threshold``), 0 unless the command exceeds 0.1 m/s.

    legged_gym ``LeggedRobot._reward_feet_air_time`` (Isaac Lab ``mdp.feet_air_time``,
    threshold 0.5 s both): a foot lands on the first step its filtered contact (contact
    now or at the previous step) is on after a step off the ground; its air time counts
    that step too. Steps longer than ``threshold`` pay, shorter ones cost, so a weight > 0
    asks for a gait of long swings rather than shuffling. The filter hides a single step
    off the ground: k >= 2 steps off give k * dt - threshold on landing. The env keeps
    the counter (``EpisodeState.feet_air_time``, zeroed where an env is placed) and
    advances it in its step math only while this term is among its reward terms.

    Examples:
        >>> import torch
        >>> from types import SimpleNamespace
        >>> ctx = SimpleNamespace(feet_air_time=torch.tensor([[0.3, 0.0, 0.0, 0.0]]), dt=0.02,
        ...                       contact_filtered=torch.tensor([[True, True, False, False]]),
        ...                       command_vel=torch.tensor([0.5]))
        >>> round(float(feet_air_time(ctx, threshold=0.25)), 4)  # (0.3 + 0.02) - 0.25 for the landing foot
        0.07
    """
    air = ctx.feet_air_time
    landing = (air > 0) & ctx.contact_filtered
    value = ((air + ctx.dt - threshold) * landing).sum(-1)
    return value * (ctx.command_vel.abs() > 0.1)


#: The built-in term functions by name.
REWARD_TERMS: dict[str, Callable[[RewardContext], torch.Tensor]] = {
    f.__name__: f
    for f in (tracking_goal_vel, tracking_yaw, lin_vel_z, ang_vel_xy, orientation, dof_acc, collision,
              action_rate, delta_torques, torques, hip_pos, dof_error, feet_stumble, feet_edge, alive,
              feet_air_time)
}

#: Built-in terms outside paper Table III, off unless a config gives them a weight (``rewards: {alive: 0.5}``).
OPTIONAL_REWARD_TERMS: tuple[str, ...] = ("alive", "feet_air_time")

# What a built-in term's params must be, checked when a RewardTerm of that function is made.
_PARAM_RULES: dict[Callable[..., torch.Tensor], dict[str, Callable[[Any], str | None]]] = {
    feet_air_time: {"threshold": non_negative_number},
}

# Paper Table III (lin_vel_z: the paper's -1.5; EP uses -1.0).
PAPER_REWARD_SCALES: dict[str, float] = {
    "tracking_goal_vel": 1.5,
    "tracking_yaw": 0.5,
    "lin_vel_z": -1.5,
    "ang_vel_xy": -0.05,
    "orientation": -1.0,
    "dof_acc": -2.5e-7,
    "collision": -10.0,
    "action_rate": -0.1,
    "delta_torques": -1.0e-7,
    "torques": -1.0e-5,
    "hip_pos": -0.5,
    "dof_error": -0.04,
    "feet_stumble": -1.0,
    "feet_edge": -1.0,
}

#: The env's default reward: every paper Table III term with its weight, in this order.
PAPER_REWARD_TERMS: dict[str, RewardTerm] = {
    name: RewardTerm(REWARD_TERMS[name], weight) for name, weight in PAPER_REWARD_SCALES.items()
}


def resolve_reward_terms(overrides: Mapping[str, "float | Mapping[str, Any] | RewardTerm | None"] | None = None,
                         base: Mapping[str, RewardTerm] = PAPER_REWARD_TERMS) -> dict[str, RewardTerm]:
    """The terms an env computes: ``base`` with ``overrides`` applied, in order.

    A term of :data:`OPTIONAL_REWARD_TERMS` that ``base`` lacks is added (after the
    others) by giving it a weight.

    Args:
        overrides: per name, a number (the weight of that term of ``base``), ``None``
            (drop it), a dict ``{"weight": w, "params": {...}}`` (either key may be left
            out for a term of ``base``; its params are updated, not replaced) or a
            :class:`RewardTerm` (replace it, or add it after the others).
        base: the term set to start from.

    Raises:
        ConfigError: naming the term, for a weight of a term ``base`` lacks, a param its
            function does not take or a value of another kind.

    Examples:
        >>> terms = resolve_reward_terms({"torques": -2e-5, "feet_edge": None})
        >>> terms["torques"].weight, "feet_edge" in terms, len(terms)
        (-2e-05, False, 13)
        >>> terms = resolve_reward_terms({"feet_air_time": {"weight": 1.0, "params": {"threshold": 0.25}}})
        >>> terms["feet_air_time"].weight, terms["feet_air_time"].params
        (1.0, {'threshold': 0.25})
    """
    terms = dict(base)
    if overrides is None:
        return terms
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"rewards must be a dict of term -> weight, None or RewardTerm, got {type(overrides).__name__}")
    for name, value in overrides.items():
        if not isinstance(name, str):
            raise ConfigError(f"rewards: term names must be strings, got {name!r}")
        if value is None:
            terms.pop(name, None)
        elif isinstance(value, RewardTerm):
            terms[name] = value
        elif isinstance(value, Mapping):
            terms[name] = _term_from_dict(name, value, terms.get(name))
        elif name not in terms and name in OPTIONAL_REWARD_TERMS:
            terms[name] = RewardTerm(REWARD_TERMS[name], require(f"rewards.{name}", value, finite_number))
        elif name not in terms:
            raise ConfigError(f"rewards: unknown term {name!r}; expected some of "
                              f"{sorted(set(terms) | set(OPTIONAL_REWARD_TERMS))}, or a RewardTerm to add one")
        else:
            terms[name] = terms[name].with_weight(require(f"rewards.{name}", value, finite_number))
    return terms


def _term_from_dict(name: str, value: Mapping[str, Any], current: RewardTerm | None) -> RewardTerm:
    """The term ``{"weight": w, "params": {...}}`` makes of ``current`` (or of the optional built-in ``name``)."""
    if set(value) - {"weight", "params"}:
        raise ConfigError(f"rewards.{name}: expected the keys weight and params, got {sorted(value)}")
    if current is None:
        if name not in OPTIONAL_REWARD_TERMS:
            raise ConfigError(f"rewards: unknown term {name!r}; expected some of {sorted(OPTIONAL_REWARD_TERMS)} "
                              f"or a term of the base set to change, or a RewardTerm to add one")
        if "weight" not in value:
            raise ConfigError(f"rewards.{name}.weight is missing: {name} is off unless given a weight")
        current = RewardTerm(REWARD_TERMS[name], 0.0)
    params = value.get("params") or {}
    if not isinstance(params, Mapping):
        raise ConfigError(f"rewards.{name}.params must be a dict of keyword arguments, got {params!r}")
    signature = list(inspect.signature(current.func).parameters.values())[1:]  # after the context
    accepted = [p.name for p in signature]
    unknown = sorted(set(params) - set(accepted))
    if unknown and not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature):
        raise ConfigError(f"rewards.{name}.params: unknown {unknown}; {current.func.__name__} takes {accepted}")
    weight = require(f"rewards.{name}.weight", value.get("weight", current.weight), finite_number)
    return dataclasses.replace(current, weight=weight, params={**current.params, **params})


def reward_coefficients(terms: Sequence[RewardTerm], dt: float, dtype: torch.dtype = torch.float64,
                        device: torch.device | str | None = None) -> torch.Tensor:
    """(num_terms,) weight * dt per term of ``terms``, in order.

    What :func:`reward_matrix` multiplies the term values by; built once by a caller
    that keeps it (a compiled step takes it as an input, not as a cached constant).

    Examples:
        >>> reward_coefficients([PAPER_REWARD_TERMS["tracking_goal_vel"]], 0.02)
        tensor([0.0300], dtype=torch.float64)
    """
    return torch.tensor([term.weight * dt for term in terms], dtype=dtype, device=device)


def reward_matrix(ctx: RewardContext, terms: Sequence[RewardTerm], coefficients: torch.Tensor,
                  clip_at_zero: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Total reward and the scaled terms (n, num_terms), given :func:`reward_coefficients` of ``terms``.

    Each scaled term is weight * dt * value, so that they add up to the total before
    the clip at 0 (EP's ``only_positive_rewards``). Free of data-dependent control flow:
    the terms computed depend only on ``terms``, so ``torch.compile`` traces it into one
    graph (see :mod:`parkour_torchrl.envs.step_math`).

    Examples:
        >>> import torch
        >>> from parkour_torchrl.envs.state import RobotState
        >>> n = 2
        >>> s = RobotState.from_base(torch.zeros(n, 3), torch.tensor([[1.0, 0, 0, 0]] * n),
        ...     torch.tensor([[0.5, 0, 0]] * n), torch.zeros(n, 3), torch.zeros(n, 12), torch.zeros(n, 12),
        ...     torch.zeros(n, 12), torch.zeros(n, 4, 3), torch.zeros(n, 4, 3), torch.zeros(n, 9, 3))
        >>> ctx = RewardContext(s, torch.zeros(n, 12), torch.zeros(n, 12), torch.zeros(n, 12), torch.zeros(n, 12),
        ...     0.02, torch.zeros(12), torch.ones(n, dtype=torch.bool), torch.full((n,), 0.5),
        ...     torch.tensor([[5.0, 0, 0]] * n), torch.zeros(n), torch.zeros(n, 4, dtype=torch.bool),
        ...     torch.zeros(n, 4, dtype=torch.bool), torch.zeros(n, dtype=torch.long))
        >>> terms = [PAPER_REWARD_TERMS["tracking_goal_vel"]]
        >>> total, scaled = reward_matrix(ctx, terms, reward_coefficients(terms, 0.02))
        >>> round(float(scaled[0, 0]), 4)
        0.03
    """
    base = ctx.state.base_pos
    if not terms:
        return base.new_zeros(base.shape[0]), base.new_zeros(base.shape[0], 0)
    values = torch.stack([term(ctx) for term in terms], dim=-1).to(base.dtype)
    # one op scales every term, one sums them
    scaled = values * coefficients
    total = scaled.sum(-1)
    if clip_at_zero:
        total = total.clamp_min(0.0)
    return total, scaled
