"""Observation terms: small functions of a :class:`RobotState` and the episode context.

Widths, order and scales come from :mod:`parkour_torchrl.layout`; nothing here
redefines them. Every function returns tensors of its inputs' dtype and device (float64
on CPU's mujoco_batch, float32 on a GPU backend); the env casts once. None branches on
tensor values, so each traces into one ``torch.compile`` graph
(:mod:`parkour_torchrl.envs.step_math`).
"""

from __future__ import annotations

from typing import Callable

import torch

from parkour_torchrl import layout
from parkour_torchrl.envs.goals import goal_at
from parkour_torchrl.envs.state import RobotState
from parkour_torchrl.robots import go2
from parkour_torchrl.sim.ops import squared_norm, wrap_to_pi


def foot_contact(foot_force: torch.Tensor, last_contact: torch.Tensor,
                 threshold: float = go2.FOOT_CONTACT_THRESHOLD_N) -> tuple[torch.Tensor, torch.Tensor]:
    """EP's filtered foot contact: ``|f| > threshold`` now or at the previous step.

    Args:
        foot_force: (n, 4, 3) contact force on each foot.
        last_contact: (n, 4) bool, the raw contact of the previous step.
        threshold: contact force threshold in newtons.

    Returns:
        ``(contact, filtered)``: the raw contact (to keep for the next step) and the
        filtered one the observation and rewards use, both (n, 4) bool.

    Examples:
        >>> import torch
        >>> f = torch.tensor([[[0, 0, 5.0], [0, 0, 1.0], [0, 0, 0], [3.0, 0, 0]]])
        >>> raw, filt = foot_contact(f, torch.tensor([[False, True, False, False]]))
        >>> raw.tolist(), filt.tolist()
        ([[True, False, False, True]], [[True, True, False, True]])
    """
    contact = squared_norm(foot_force) > threshold * threshold
    return contact, contact | last_contact


def proprio_components(state: RobotState, command_vel: torch.Tensor, default_joint_pos: torch.Tensor,
                       last_action: torch.Tensor, contact_filtered: torch.Tensor) -> dict[str, torch.Tensor]:
    """The proprioceptive components of the paper's o_t^proprio (EP ``compute_observations``), scaled as ``layout.PROPRIO_SCALES``.

    Args:
        state: the robot state.
        command_vel: (n,) forward-velocity command (m/s).
        default_joint_pos: (12,) default pose.
        last_action: (n, 12) the previous policy action.
        contact_filtered: (n, 4) bool filtered foot contact.

    Returns:
        A dict keyed by ``layout.PROPRIO_KEYS``, each (n, width).

    Examples:
        >>> import torch
        >>> from parkour_torchrl import layout
        >>> from parkour_torchrl.envs.state import RobotState
        >>> n = 3
        >>> s = RobotState.from_base(torch.zeros(n, 3), torch.tensor([[1.0, 0, 0, 0]] * n),
        ...     torch.zeros(n, 3), torch.ones(n, 3), torch.zeros(n, 12), torch.zeros(n, 12),
        ...     torch.zeros(n, 12), torch.zeros(n, 4, 3), torch.zeros(n, 4, 3), torch.zeros(n, 9, 3))
        >>> obs = proprio_components(s, torch.full((n,), 0.5), torch.zeros(12), torch.zeros(n, 12),
        ...                          torch.ones(n, 4, dtype=torch.bool))
        >>> {k: tuple(v.shape) for k, v in obs.items()} == {k: (n, w) for k, w in layout.PROPRIO_DIMS.items()}
        True
        >>> obs["ang_vel"][0].tolist(), obs["command"][0].tolist(), obs["foot_contact"][0].tolist()
        ([0.25, 0.25, 0.25], [0.0, 0.0, 0.5], [0.5, 0.5, 0.5, 0.5])
    """
    s = layout.PROPRIO_SCALES
    return {
        "ang_vel": state.base_ang_vel * s["ang_vel"],
        "rotation": torch.stack([state.roll, state.pitch], dim=-1) * s["rotation"],
        "command": command(command_vel.to(state.base_pos.dtype)),
        "joint_pos": (state.joint_pos - default_joint_pos) * s["joint_pos"],
        "joint_vel": state.joint_vel * s["joint_vel"],
        "last_action": last_action.to(state.joint_pos.dtype) * s["last_action"],
        "foot_contact": (contact_filtered.to(state.joint_pos.dtype) - 0.5) * s["foot_contact"],
    }


def command(command_vel: torch.Tensor) -> torch.Tensor:
    """The scaled ``command`` component (n, 3): EP's two zeros, then the forward velocity."""
    # padding the one scaled column: the same values as scaling a zero-filled row, without
    # the index_put of a column write (and one op fewer to compile)
    width = layout.PROPRIO_DIMS["command"]
    return torch.nn.functional.pad((command_vel * layout.PROPRIO_SCALES["command"])[:, None], (width - 1, 0))


def concat_proprio(components: dict[str, torch.Tensor]) -> torch.Tensor:
    """The flat 48-vector, in ``layout.PROPRIO_LAYOUT`` order."""
    return torch.cat([components[k] for k in layout.PROPRIO_KEYS], dim=-1)


def goal_yaws(base_pos: torch.Tensor, goal: torch.Tensor, next_goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World yaw from the base to the current and to the next goal (each (n,))."""
    rel = goal[:, :2] - base_pos[:, :2]
    rel_next = next_goal[:, :2] - base_pos[:, :2]
    return torch.atan2(rel[:, 1], rel[:, 0]), torch.atan2(rel_next[:, 1], rel_next[:, 0])


def heading(yaw: torch.Tensor, target_yaw: torch.Tensor, next_target_yaw: torch.Tensor) -> torch.Tensor:
    """delta_yaw to the current and next goal, wrapped to [-pi, pi): (n, 2).

    Examples:
        >>> import torch
        >>> heading(torch.tensor([0.1]), torch.tensor([0.3]), torch.tensor([3.0])).round(decimals=3)
        tensor([[0.2000, 2.9000]])
    """
    return torch.stack([wrap_to_pi(target_yaw - yaw), wrap_to_pi(next_target_yaw - yaw)], dim=-1)


def scandot_offsets(dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
    """(132, 2) base-frame xy of the scandots, x-major over ``layout.SCANDOTS_X`` x ``layout.SCANDOTS_Y``."""
    x = torch.tensor(layout.SCANDOTS_X, dtype=dtype, device=device)
    y = torch.tensor(layout.SCANDOTS_Y, dtype=dtype, device=device)
    gx, gy = torch.meshgrid(x, y, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)


def scan_heights(base_pos: torch.Tensor, yaw: torch.Tensor, offsets: torch.Tensor,
                 height_at: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """(n, k) ground heights under EP's scandots: points around the base rotated by yaw only.

    Args:
        base_pos: (n, 3).
        yaw: (n,).
        offsets: (k, 2) base-frame xy of the points (:func:`scandot_offsets`).
        height_at: ground height look-up, world xy (..., 2) -> (...).
    """
    c, s = yaw.cos()[:, None], yaw.sin()[:, None]
    ox, oy = offsets[:, 0], offsets[:, 1]
    # x = base_x + c*ox - s*oy, y = base_y + s*ox + c*oy, written straight into the
    # interleaved (n, k, 2) points: stacking two (n, k) results measured ~2x slower at 256 envs
    c_ox = c * ox
    xy = torch.empty(base_pos.shape[0], offsets.shape[0], 2, dtype=torch.promote_types(base_pos.dtype, c_ox.dtype),
                     device=base_pos.device)
    x, y = xy.unbind(-1)
    torch.add(base_pos[:, :1], c_ox, out=x).sub_(s * oy)
    torch.add(base_pos[:, 1:2], s * ox, out=y).add_(c * oy)
    return height_at(xy).to(base_pos.dtype)


def scandots_from_heights(base_pos: torch.Tensor, heights: torch.Tensor) -> torch.Tensor:
    """EP's scan values ``clip(base_z - 0.3 - h, -1, 1)`` from the current base height and :func:`scan_heights`."""
    return (base_pos[:, 2:3] - 0.3 - heights).clamp(-1.0, 1.0)


def scandots(base_pos: torch.Tensor, yaw: torch.Tensor, offsets: torch.Tensor,
             height_at: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """EP's height scan: ``clip(base_z - 0.3 - h, -1, 1)`` at points rotated by yaw only.

    The arguments are :func:`scan_heights`'; the env splits the two steps, since EP
    refreshes the heights less often than it reads the base height.

    Returns:
        (n, k) scan values.

    Examples:
        >>> import torch
        >>> flat = lambda xy: torch.zeros(xy.shape[:-1], dtype=xy.dtype)
        >>> scan = scandots(torch.tensor([[0.0, 0.0, 0.5]]), torch.zeros(1), scandot_offsets(), flat)
        >>> scan.shape, round(float(scan[0, 0]), 6)
        (torch.Size([1, 132]), 0.2)
    """
    return scandots_from_heights(base_pos, scan_heights(base_pos, yaw, offsets, height_at))


def priv_robot(state: RobotState) -> torch.Tensor:
    """True base-frame linear velocity scaled by ``layout.LIN_VEL_SCALE``, padded with zeros to 9."""
    scaled = state.base_lin_vel * layout.LIN_VEL_SCALE
    return torch.nn.functional.pad(scaled, (0, layout.PRIV_ROBOT_DIM - scaled.shape[-1]))


def priv_phys_center(dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
    """(29,) the value subtracted from each sampled e_phys entry (``layout.PRIV_PHYS_CENTER``, 0 elsewhere).

    Examples:
        >>> c = priv_phys_center()
        >>> c[:5].tolist(), c[5:].unique().tolist()
        ([0.0, 0.0, 0.0, 0.0, 0.0], [1.0])
    """
    return torch.cat([torch.full((width,), layout.PRIV_PHYS_CENTER.get(name, 0.0), dtype=dtype, device=device)
                      for name, width in layout.PRIV_PHYS_LAYOUT])


def priv_phys(com_offset: torch.Tensor, added_mass: torch.Tensor, friction: torch.Tensor,
              kp_strength: torch.Tensor, kd_strength: torch.Tensor) -> torch.Tensor:
    """e_phys in ``layout.PRIV_PHYS_LAYOUT`` order: the sampled randomisation values, (n, 29)."""
    parts = {"com_offset": com_offset, "added_mass": added_mass[:, None], "friction": friction[:, None],
             "kp_strength": kp_strength, "kd_strength": kd_strength}
    return torch.cat([parts[name] for name, _ in layout.PRIV_PHYS_LAYOUT], dim=-1)


def placed_observation(state: RobotState, episode, sel: slice | torch.Tensor, default_joint_pos: torch.Tensor,
                       offsets: torch.Tensor, height_at: Callable[[torch.Tensor], torch.Tensor],
                       contact: torch.Tensor | None = None) -> tuple[dict[str, torch.Tensor | float], torch.Tensor]:
    """The observation parts of robots just placed, and the ground under their scandots.

    The reset path (its batch varies); a step's parts come from its step math. The
    heading and the scandot heights are fresh, the reward terms zero.

    Args:
        state: the state of the envs ``sel`` selects.
        episode: the env's :class:`~parkour_torchrl.envs.episode.EpisodeState` (all envs).
        sel: the envs (``slice(None)``: all).
        default_joint_pos, offsets, height_at: as for :func:`proprio_components` and :func:`scan_heights`.
        contact: (k, 4) bool filtered contact (None: from the state and the last contact).

    Returns:
        ``(parts, heights)``: keyword arguments of ``PackedLayout.pack`` and (k, 132).
    """
    if contact is None:
        contact = foot_contact(state.foot_force, episode.last_contact[sel])[1]
    components = proprio_components(state, episode.command_vel[sel], default_joint_pos, episode.last_action[sel],
                                    contact)
    yaws = goal_yaws(state.base_pos, goal_at(episode.goals, episode.goal_index)[sel],
                     goal_at(episode.goals, episode.goal_index + 1)[sel])
    heights = scan_heights(state.base_pos, state.yaw, offsets, height_at)
    parts = dict(proprio=concat_proprio(components), heading=heading(state.yaw, *yaws),
                 scandots=scandots_from_heights(state.base_pos, heights), priv_phys=episode.priv_phys[sel],
                 priv_robot=priv_robot(state), reward_terms=0.0,
                 episode_distance=(state.base_pos[:, :2] - episode.spawn[sel, :2]).norm(dim=-1, keepdim=True))
    return parts, heights
