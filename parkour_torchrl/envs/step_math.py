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

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple

import torch

from parkour_torchrl.envs import observations as obs_fns
from parkour_torchrl.envs import terminations as term_fns
from parkour_torchrl.envs.goals import GoalTracker, advance_goals, goal_at
from parkour_torchrl.envs.rewards import RewardContext, reward_coefficients, reward_matrix
from parkour_torchrl.envs.state import RobotState


@dataclass(frozen=True)
class StepMathConfig:
    """The constants of the step math (Python numbers: compiled into the graph).

    Attributes:
        reward_names: the reward terms computed, in the env's ``reward_scales`` order.
        clip_reward_at_zero: clip the total reward at 0 from below.
        dt: the policy step (s).
        max_roll, max_pitch, min_base_height: the failure limits (rad, rad, m).
        max_episode_steps: the time-out, in policy steps.
        reach_radius: goal reach radius (m).
        reach_delay_steps: steps a goal must stay reached before the next one activates.
        feet_edge_min_level: ``feet_edge`` applies only above this terrain level.
    """

    reward_names: tuple[str, ...]
    clip_reward_at_zero: bool
    dt: float
    max_roll: float = term_fns.MAX_ROLL
    max_pitch: float = term_fns.MAX_PITCH
    min_base_height: float = term_fns.MIN_BASE_HEIGHT
    max_episode_steps: int = 1000
    reach_radius: float = 0.2
    reach_delay_steps: int = 5
    feet_edge_min_level: int = 3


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
        failed: (n,) bool roll, pitch or height termination.
        timed_out: (n,) bool, the episode has run ``max_episode_steps``.
        proprio: (n, 48) the proprio vector (``layout.PROPRIO_LAYOUT``), this step's action
            as its last action.
        heading: (n, 2) wrapped yaw errors to the active and the next goal.
        scandots: (n, 132) from this step's base height and ``scan_heights``.
        priv_robot: (n, 9).
        episode_distance: (n, 1) xy distance from the spawn point.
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


def post_physics_math(
    config: StepMathConfig,
    state: RobotState,
    *,
    action: torch.Tensor,
    last_action: torch.Tensor,
    last_joint_vel: torch.Tensor,
    last_joint_torque: torch.Tensor,
    last_contact: torch.Tensor,
    default_joint_pos: torch.Tensor,
    is_flat: torch.Tensor,
    command_vel: torch.Tensor,
    goals: torch.Tensor,
    goal_index: torch.Tensor,
    reach_timer: torch.Tensor,
    terrain_level: torch.Tensor,
    feet_on_edge: torch.Tensor,
    spawn: torch.Tensor,
    episode_step: torch.Tensor,
    scan_heights: torch.Tensor,
    reward_coefficients: torch.Tensor,
) -> StepMathOutput:
    """The post-physics math of one all-envs step, in the env's order, from the functions it calls.

    Args:
        config: the constants.
        state: the state read after the step.
        action: (n, 12) this step's clipped action.
        last_action: (n, 12) the previous step's action.
        last_joint_vel, last_joint_torque: (n, 12) one policy step earlier.
        last_contact: (n, 4) bool, the previous step's raw contact.
        default_joint_pos: (12,).
        is_flat: (n,) bool flat tile.
        command_vel: (n,) forward-velocity command (after any resampling this step).
        goals: (n, num_goals, 3); ``goal_index``, ``reach_timer``: (n,) long, the tracker's
            state before the step.
        terrain_level: (n,) long terrain row.
        feet_on_edge: (n, 4) bool, ``TerrainGrid.edge_at`` of the feet's xy.
        spawn: (n, 3) spawn point (its z is the failure height's ground).
        episode_step: (n,) long, steps of the episode including this one.
        scan_heights: (n, 132) ground under the scandots (this step's on a refresh step,
            else the last refresh's).
        reward_coefficients: (num_terms,) :func:`~parkour_torchrl.envs.rewards.reward_coefficients`.

    Returns:
        A :class:`StepMathOutput`.
    """
    contact, contact_filtered = obs_fns.foot_contact(state.foot_force, last_contact)
    goal_index, reach_timer, finished = advance_goals(state.base_pos, goals, goal_index, reach_timer,
                                                      config.reach_radius, config.reach_delay_steps)
    goal = goal_at(goals, goal_index)
    target_yaw, next_target_yaw = obs_fns.goal_yaws(state.base_pos, goal, goal_at(goals, goal_index + 1))
    ctx = RewardContext(
        state=state, action=action, last_action=last_action, last_joint_vel=last_joint_vel,
        last_joint_torque=last_joint_torque, dt=config.dt, default_joint_pos=default_joint_pos, is_flat=is_flat,
        command_vel=command_vel, goal_pos=goal, target_yaw=target_yaw, contact_filtered=contact_filtered,
        feet_on_edge=feet_on_edge, terrain_level=terrain_level, feet_edge_min_level=config.feet_edge_min_level,
    )
    reward, terms = reward_matrix(ctx, config.reward_names, reward_coefficients, config.clip_reward_at_zero)
    failed = term_fns.failure(state, spawn[:, 2], config.max_roll, config.max_pitch, config.min_base_height)
    timed_out = term_fns.time_out(episode_step, config.max_episode_steps)
    components = obs_fns.proprio_components(state, command_vel, default_joint_pos, action, contact_filtered)
    return StepMathOutput(
        contact=contact, contact_filtered=contact_filtered, goal_index=goal_index, reach_timer=reach_timer,
        finished=finished, target_yaw=target_yaw, next_target_yaw=next_target_yaw, reward=reward,
        reward_terms=terms, failed=failed, timed_out=timed_out, proprio=obs_fns.concat_proprio(components),
        heading=obs_fns.heading(state.yaw, target_yaw, next_target_yaw),
        scandots=obs_fns.scandots_from_heights(state.base_pos, scan_heights),
        priv_robot=obs_fns.priv_robot(state),
        episode_distance=(state.base_pos[:, :2] - spawn[:, :2]).norm(dim=-1, keepdim=True),
    )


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
        reward_scales: coefficient per reward term (the env's validated ``reward_scales``).
        clip_reward_at_zero: clip the total reward at 0 from below.
        dt: the policy step (s).
        compile: run the math through ``torch.compile`` (inductor, one graph, static
            shapes). The first call compiles (tens of seconds on a small CPU; inductor's
            on-disk cache makes later processes faster); each further call with the same
            shapes, dtypes and devices reuses it.
        dtype, device: of the state the math will see (the reward coefficients are built there).
        **constants: the remaining :class:`StepMathConfig` fields.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.envs.rewards import PAPER_REWARD_SCALES
        >>> math_ = StepMath(PAPER_REWARD_SCALES, True, 0.02)
        >>> math_.compiled, math_.config.reward_names[:2]
        (False, ('tracking_goal_vel', 'tracking_yaw'))
    """

    def __init__(self, reward_scales: Mapping[str, float], clip_reward_at_zero: bool, dt: float, *,
                 compile: bool = False, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None,
                 **constants):
        if not isinstance(compile, bool):
            raise ValueError(f"compile must be a bool, got {compile!r}")
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.config = StepMathConfig(reward_names=tuple(reward_scales), clip_reward_at_zero=clip_reward_at_zero,
                                     dt=float(dt), **constants)
        self.reward_coefficients = reward_coefficients(reward_scales, float(dt), dtype, device)
        self.compiled = compile
        if compile:
            # fullgraph: a graph break would silently fall back to eager per op; dynamic=False:
            # the step path's shapes never change, and static shapes fuse best
            self._fn = torch.compile(post_physics_math, fullgraph=True, dynamic=False)
        else:
            self._fn = post_physics_math

    def __call__(self, state: RobotState, goals: GoalTracker, **inputs: torch.Tensor) -> StepMathOutput:
        """Run the step math for all envs and advance ``goals`` in place.

        Args:
            state: the state read after the step.
            goals: the env's tracker; its goal index and reach timer are updated from the output.
            **inputs: the other keyword arguments of :func:`post_physics_math` except
                ``goals``, ``goal_index``, ``reach_timer`` and ``reward_coefficients``.
        """
        if self.compiled:
            # inductor specialises on strides: the env's first-step buffers are fresh
            # (contiguous) where later steps pass views of the state, which would compile twice
            inputs = {name: value.contiguous() for name, value in inputs.items()}
        out = self._fn(self.config, state, goals=goals.goals, goal_index=goals.goal_index,
                       reach_timer=goals.reach_timer, reward_coefficients=self.reward_coefficients, **inputs)
        goals.assign(out.goal_index, out.reach_timer)
        return out
