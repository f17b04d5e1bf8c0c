"""The env's per-step tensor math after the physics, as one function, eager or compiled.

Everything :class:`~parkour_torchrl.envs.parkour_env.ParkourEnv` computes from the
state read after a step, for all envs at once (contacts, goal switching, goal yaws,
reward terms, terminations, the proprio vector, heading, scandots, ``priv_robot`` and
the distance walked), is :func:`post_physics_math`: about a hundred small ops on
(num_envs, <= 132) tensors. Run eagerly each op is one ATen call whose dispatch costs
more than its arithmetic at a few hundred envs; on a GPU each is also a kernel
launch. :class:`StepMath` holds the function either eager or through
``torch.compile`` (inductor, ``fullgraph=True``, ``dynamic=False``), which fuses it into
a few kernels behind one guard check.

Only the step path is compiled: it always sees every env, so its shapes never change
and it compiles once per (num_envs, dtype, device). Partial resets, whose batch varies,
keep calling the eager functions of :mod:`.observations`.

The reads that are not tensor math stay outside: the terrain look-ups
(``TerrainGrid.edge_at``, ``height_at``) are passed in as their results
(``feet_on_edge``, ``scan_heights``), and the env keeps its own bookkeeping (divergence,
the packed observation buffer).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, NamedTuple

import torch

from parkour_torchrl.envs import observations as obs_fns
from parkour_torchrl.envs import terminations as term_fns
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.goals import GoalRule, goal_at
from parkour_torchrl.envs.rewards import RewardContext, RewardTerm, feet_air_time, reward_coefficients, reward_matrix
from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.config import boolean, positive_number, require


@dataclass(frozen=True)
class StepMathConfig:
    """The constants of the step math (Python numbers: compiled into the graph).

    Attributes:
        reward_names: the reward terms computed, in the env's ``reward_terms`` order.
        reward_terms: the :class:`~parkour_torchrl.envs.rewards.RewardTerm` of each name.
        clip_reward_at_zero: clip the total reward at 0 from below.
        dt: the policy step (s).
        termination_terms: the :class:`~parkour_torchrl.envs.terminations.TerminationTerm` s checked.
        max_episode_steps: the time-out, in policy steps.
        goal_rule: when a goal counts as reached (:class:`~parkour_torchrl.envs.goals.GoalRule`).
        feet_edge_min_level: ``feet_edge`` applies only above this terrain level.
        termination_penalty: added to the (clipped) reward of a step that ends in a failure.
        track_feet_air_time: advance ``EpisodeState.feet_air_time`` (on while a
            ``feet_air_time`` reward term is computed; off, the counter stays as it is and
            the step costs nothing more).
    """

    reward_names: tuple[str, ...]
    reward_terms: tuple[RewardTerm, ...]
    clip_reward_at_zero: bool
    dt: float
    termination_terms: tuple[term_fns.TerminationTerm, ...] = tuple(term_fns.EP_TERMINATION_TERMS.values())
    max_episode_steps: int = 1000
    goal_rule: GoalRule = GoalRule()
    feet_edge_min_level: int = 3
    termination_penalty: float = 0.0
    track_feet_air_time: bool = False


class StepMathOutput(NamedTuple):
    """What :func:`post_physics_math` returns, all batched over the ``n`` envs.

    Attributes:
        contact: (n, 4) bool raw foot contact, the next step's ``last_contact``.
        contact_filtered: (n, 4) bool, contact now or at the previous step.
        goal_index, reach_timer: (n,) long, the goal tracker's new state.
        finished: (n,) bool, the env has just passed its last goal.
        target_yaw, next_target_yaw: (n,) world yaw to the active and the next goal.
        reward: (n,) total reward (clipped as configured).
        reward_terms: (n, num_terms) scaled terms in ``reward_names`` order.
        failed: (n,) bool, a failure term ended the episode (EP: roll, pitch or height).
        timed_out: (n,) bool, a time-out term ended it (EP: ``max_episode_steps`` run, or
            the last goal passed).
        proprio: (n, 48) the proprio vector (``layout.PROPRIO_LAYOUT``), this step's action
            as its last action.
        heading: (n, 2) wrapped yaw errors to the active and the next goal.
        scandots: (n, 132) from this step's base height and ``scan_heights``.
        priv_robot: (n, 9).
        episode_distance: (n, 1) xy distance from the spawn point.
        feet_air_time: (n, 4) the next step's ``EpisodeState.feet_air_time`` (the one
            given, unchanged, unless ``track_feet_air_time``).
    """

    contact: torch.Tensor
    contact_filtered: torch.Tensor
    goal_index: torch.Tensor
    reach_timer: torch.Tensor
    finished: torch.Tensor
    target_yaw: torch.Tensor
    next_target_yaw: torch.Tensor
    reward: torch.Tensor
    reward_terms: torch.Tensor
    failed: torch.Tensor
    timed_out: torch.Tensor
    proprio: torch.Tensor
    heading: torch.Tensor
    scandots: torch.Tensor
    priv_robot: torch.Tensor
    episode_distance: torch.Tensor
    feet_air_time: torch.Tensor


def post_physics_math(
    config: StepMathConfig,
    state: RobotState,
    episode: EpisodeState,
    *,
    action: torch.Tensor,
    default_joint_pos: torch.Tensor,
    feet_on_edge: torch.Tensor,
    reward_coefficients: torch.Tensor,
    extras: Mapping[str, torch.Tensor] | None = None,
) -> StepMathOutput:
    """The post-physics math of one all-envs step, in the env's order, from the functions it calls.

    Args:
        config: the constants.
        state: the state read after the step.
        episode: the episode state before the step's math (read, not written): its
            ``command_vel`` after any resampling this step, its ``episode_step``
            including this step, its ``scan_heights`` this step's on a refresh step (else
            the last refresh's). Any object with the fields of
            :class:`~parkour_torchrl.envs.episode.EpisodeState` will do.
        action: (n, 12) this step's clipped action.
        default_joint_pos: (12,).
        feet_on_edge: (n, 4) bool, ``TerrainGrid.edge_at`` of the feet's xy.
        reward_coefficients: (num_terms,) :func:`~parkour_torchrl.envs.rewards.reward_coefficients`.
        extras: the values of the terms' declared inputs, by name (both contexts' ``extras``).

    Returns:
        A :class:`StepMathOutput`.
    """
    ep = episode
    contact, contact_filtered = obs_fns.foot_contact(state.foot_force, ep.last_contact)
    goals = ep.goals
    goal_index, reach_timer, finished = config.goal_rule.advance(state.base_pos, goals, ep.goal_index, ep.reach_timer)
    goal = goal_at(goals, goal_index)
    target_yaw, next_target_yaw = obs_fns.goal_yaws(state.base_pos, goal, goal_at(goals, goal_index + 1))
    extras = {} if extras is None else extras
    command_vel = ep.command_vel
    ctx = RewardContext(
        state=state, action=action, last_action=ep.last_action, last_joint_vel=ep.last_joint_vel,
        last_joint_torque=ep.last_joint_torque, dt=config.dt, default_joint_pos=default_joint_pos,
        is_flat=ep.is_flat, command_vel=command_vel, goal_pos=goal, target_yaw=target_yaw,
        contact_filtered=contact_filtered, feet_on_edge=feet_on_edge, terrain_level=ep.terrain_level,
        feet_edge_min_level=config.feet_edge_min_level, extras=extras, feet_air_time=ep.feet_air_time,
    )
    reward, terms = reward_matrix(ctx, config.reward_terms, reward_coefficients, config.clip_reward_at_zero)
    ending = term_fns.TerminationContext(state=state, spawn=ep.spawn, episode_step=ep.episode_step,
                                         max_episode_steps=config.max_episode_steps, goals_passed=finished,
                                         extras=extras)
    failed, timed_out = term_fns.termination_flags(ending, config.termination_terms)
    if config.termination_penalty:  # after the clip, so that a fall costs something where the clipped reward is 0
        reward = reward + config.termination_penalty * failed.to(reward.dtype)
    air_time = ep.feet_air_time
    if config.track_feet_air_time:  # legged_gym: += dt every step, zeroed while the (filtered) foot is down
        air_time = (air_time + config.dt).masked_fill(contact_filtered, 0.0)
    components = obs_fns.proprio_components(state, command_vel, default_joint_pos, action, contact_filtered)
    return StepMathOutput(
        contact=contact, contact_filtered=contact_filtered, goal_index=goal_index, reach_timer=reach_timer,
        finished=finished, target_yaw=target_yaw, next_target_yaw=next_target_yaw, reward=reward,
        reward_terms=terms, failed=failed, timed_out=timed_out, proprio=obs_fns.concat_proprio(components),
        heading=obs_fns.heading(state.yaw, target_yaw, next_target_yaw),
        scandots=obs_fns.scandots_from_heights(state.base_pos, ep.scan_heights),
        priv_robot=obs_fns.priv_robot(state),
        episode_distance=(state.base_pos[:, :2] - ep.spawn[:, :2]).norm(dim=-1, keepdim=True),
        feet_air_time=air_time,
    )


#: The fields of an :class:`EpisodeState` as a NamedTuple, what the compiled math is handed.
_EpisodeFields = NamedTuple("_EpisodeFields", [(f.name, torch.Tensor) for f in dataclasses.fields(EpisodeState)])


def _contiguous(value):
    """A tensor, or each tensor of a dict (the terms' inputs), made contiguous."""
    if isinstance(value, Mapping):
        return {name: tensor.contiguous() for name, tensor in value.items()}
    return value.contiguous() if isinstance(value, torch.Tensor) else value


def inductor_available() -> bool:
    """Whether CPU inductor can build kernels here (it needs a C++ compiler on the PATH)."""
    from torch._inductor import cpp_builder  # private, but where inductor itself looks

    try:
        return bool(cpp_builder.get_cpp_compiler())
    except Exception:  # no compiler: inductor raises when it looks one up
        return False


class StepMath:
    """:func:`post_physics_math` bound to one env's constants, eager or ``torch.compile``-d.

    Args:
        reward_terms: the reward terms by name (:class:`~parkour_torchrl.envs.rewards.RewardTerm` s).
        clip_reward_at_zero: clip the total reward at 0 from below.
        dt: the policy step (s).
        termination_terms: the termination terms by name (``None``: EP's,
            :data:`~parkour_torchrl.envs.terminations.EP_TERMINATION_TERMS`).
        compile: run the math through ``torch.compile`` (inductor, one graph, static
            shapes). The first call compiles (tens of seconds on a small CPU; inductor's
            on-disk cache makes later processes faster); each further call with the same
            shapes, dtypes and devices reuses it.
        dtype, device: of the state the math will see (the reward coefficients are built there).
        **constants: the remaining :class:`StepMathConfig` fields (``goal_rule``, ...);
            ``track_feet_air_time`` defaults to whether a term's function is
            :func:`~parkour_torchrl.envs.rewards.feet_air_time`.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.envs.rewards import PAPER_REWARD_TERMS
        >>> math_ = StepMath(PAPER_REWARD_TERMS, True, 0.02)
        >>> math_.compiled, math_.config.reward_names[:2]
        (False, ('tracking_goal_vel', 'tracking_yaw'))
    """

    def __init__(self, reward_terms: Mapping[str, RewardTerm], clip_reward_at_zero: bool, dt: float, *,
                 termination_terms: Mapping[str, term_fns.TerminationTerm] | None = None, compile: bool = False,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **constants):
        require("compile", compile, boolean)
        require("dt", dt, positive_number)
        terms = dict(reward_terms)
        for name, term in terms.items():
            if not isinstance(term, RewardTerm):  # a weight alone is a config's shorthand, resolved before the env
                raise ConfigError(f"reward_terms[{name!r}] must be a RewardTerm, got {term!r}")
        endings = term_fns.EP_TERMINATION_TERMS if termination_terms is None else termination_terms
        constants.setdefault("track_feet_air_time", any(term.func is feet_air_time for term in terms.values()))
        self.config = StepMathConfig(reward_names=tuple(terms), reward_terms=tuple(terms.values()),
                                     clip_reward_at_zero=clip_reward_at_zero, dt=float(dt),
                                     termination_terms=tuple(endings.values()), **constants)
        self.reward_coefficients = reward_coefficients(tuple(terms.values()), float(dt), dtype, device)
        self.compiled = compile
        if compile:
            # fullgraph: a graph break would silently fall back to eager per op; dynamic=False:
            # the step path's shapes never change, and static shapes fuse best
            self._fn = torch.compile(post_physics_math, fullgraph=True, dynamic=False)
        else:
            self._fn = post_physics_math

    def __call__(self, state: RobotState, episode: EpisodeState, *, action: torch.Tensor,
                 default_joint_pos: torch.Tensor, feet_on_edge: torch.Tensor,
                 extras: Mapping[str, torch.Tensor] | None = None) -> StepMathOutput:
        """Run the step math for all envs and carry ``episode`` forward to the next step.

        The episode state comes back in place: its goal index and reach timer advanced,
        this step's action, joint velocities, torques and raw contact as the next step's
        ``last_*``, its feet's air time advanced (while ``track_feet_air_time``).

        Args:
            state: the state read after the step.
            episode: the env's :class:`~parkour_torchrl.envs.episode.EpisodeState`.
            action, default_joint_pos, feet_on_edge, extras: as for :func:`post_physics_math`.
        """
        view, inputs = episode, dict(action=action, default_joint_pos=default_joint_pos, feet_on_edge=feet_on_edge,
                                     extras=extras)
        if self.compiled:
            # plain tensors in a NamedTuple, which dynamo traces as it traces any tuple; inductor
            # specialises on strides: the env's first-step buffers are fresh (contiguous) where
            # later steps pass views of the state, which would compile twice
            view = _EpisodeFields(*(_contiguous(getattr(episode, name)) for name in _EpisodeFields._fields))
            inputs = {name: _contiguous(value) for name, value in inputs.items()}
        out = self._fn(self.config, state, view, reward_coefficients=self.reward_coefficients, **inputs)
        episode.goal_index, episode.reach_timer, episode.last_contact = out.goal_index, out.reach_timer, out.contact
        if self.config.track_feet_air_time:
            episode.feet_air_time = out.feet_air_time
        episode.last_action, episode.last_joint_vel, episode.last_joint_torque = action, state.joint_vel, state.joint_torque
        return out
