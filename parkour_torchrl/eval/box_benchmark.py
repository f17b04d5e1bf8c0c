"""The box benchmark: the paper's real-world test of climbing onto a 32 cm box and down its far side.

The pure part, which needs no env and is what a sim-to-sim check of an exported policy
reuses: :func:`box_trial_outcome` judges one trial from its trace (base and foot
positions, foot contacts, one row per policy step), :func:`success_interval` puts a
Wilson score interval on a success count.

Geometry (world frame, from :attr:`~parkour_torchrl.terrain.course.BoxCourse.box_extent`
``(x_min, x_max, y_min, y_max, top_z)``; foot positions are the centres of the foot
spheres, radius :data:`~parkour_torchrl.robots.go2.FOOT_RADIUS`):

* **at the box**: the foot centre lies within :data:`FACE_MARGIN` of the box's footprint
  in x and y (a foot pressed against a face sits one foot radius outside it).
* **first contact with the box face**: the first step at which a foot in contact is at
  the box and higher than :data:`LIFT_MARGIN` above resting on the ground (centre above
  ``FOOT_RADIUS + LIFT_MARGIN``): it touches the face or the top, not the ground in front.
* **on top**: the foot centre lies over the footprint (no margin) and no lower than
  :data:`TOP_MARGIN` below resting on the top (``top_z + FOOT_RADIUS - TOP_MARGIN``); a
  swing foot above the top counts. **All four feet on top** is every foot on top at the
  same step.
* **down on the far side**: every foot centre and the base beyond ``x_max`` and every
  foot below the on-top height.
* **scrambling time**: from the first contact with the box face to the first step with
  all four feet on top. A trace whose contacts never show the box before that step
  (contact flags lost, or a hand-built trace) starts the clock at that step: 0 s.
* **success**: the trial did not fall, had all four feet on top, later came down on the
  far side and reached the final goal, all within ``time_limit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import torch
from torch import Tensor

from parkour_torchrl.robots import go2
from parkour_torchrl.terrain.course import BoxCourse

__all__ = [
    "FACE_MARGIN",
    "LIFT_MARGIN",
    "TOP_MARGIN",
    "BoxTrialResult",
    "box_trial_outcome",
    "success_interval",
]

#: A foot centre within this distance (m) of the box's footprint in x and y is at the box:
#: a foot on the face sits one foot radius (2.2 cm) out, plus slack for the contact
#: sensor seeing the touch a step late.
FACE_MARGIN: float = 0.05
#: A foot centre this far (m) above resting on the ground is off the ground.
LIFT_MARGIN: float = 0.02
#: A foot centre no more than this far (m) below resting on the box's top is on top
#: (feet sink a few mm into the contact; a foot over the box's edge tilts).
TOP_MARGIN: float = 0.02


@dataclass(frozen=True)
class BoxTrialResult:
    """What one box trial did.

    Attributes:
        success: on top, then down on the far side at the final goal, no fall, within the time limit.
        fell: the trial ended by a fall (the env's termination).
        scrambling_time: s from the first contact with the box face to all four feet on
            top; ``None`` if never all four feet on top.
        time: s the trial ran (policy steps x dt).
        reached_top: all four feet on top at some step.
    """

    success: bool
    fell: bool
    scrambling_time: float | None
    time: float
    reached_top: bool


def _first(mask: Tensor) -> int | None:
    hits = mask.nonzero()
    return int(hits[0, 0]) if hits.numel() else None


def box_trial_outcome(
    course: BoxCourse,
    base_pos: Tensor,
    foot_pos: Tensor,
    foot_contact: Tensor,
    *,
    fell: bool,
    final_goal_reached: bool,
    dt: float,
    time_limit: float,
) -> BoxTrialResult:
    """Judges one box trial from its trace (the module docstring defines every term and margin).

    Args:
        course: the course the trial ran on (its ``box_extent``).
        base_pos: (T, 3) world position of the base after each policy step.
        foot_pos: (T, 4, 3) world position of each foot centre.
        foot_contact: (T, 4) bool, each foot in contact.
        fell: the trial ended by a fall.
        final_goal_reached: the trial reached the course's final goal within ``time_limit``.
        dt: s per row of the trace (the policy step).
        time_limit: s a trial may run; the trace must not be longer.

    Returns:
        A :class:`BoxTrialResult`.

    Raises:
        ValueError: shapes that do not match, an empty trace, a trace longer than ``time_limit``.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.terrain import make_box_course
        >>> course = make_box_course(0.32)          # box x in [2.5, 3.5], y in [1.2, 2.8]
        >>> def feet_at(x, z):                      # four feet around (x, 2.0) at height z
        ...     return torch.tensor([[x + 0.2, 1.9, z], [x + 0.2, 2.1, z], [x - 0.2, 1.9, z], [x - 0.2, 2.1, z]])
        >>> stand, top = go2.FOOT_RADIUS, 0.32 + go2.FOOT_RADIUS
        >>> feet = torch.stack([feet_at(1.0, stand), feet_at(2.3, 0.15), feet_at(3.0, top), feet_at(4.5, stand)])
        >>> base = feet.mean(1) + torch.tensor([0.0, 0.0, 0.28])
        >>> contact = torch.ones(4, 4, dtype=torch.bool)
        >>> r = box_trial_outcome(course, base, feet, contact, fell=False, final_goal_reached=True, dt=0.5,
        ...                       time_limit=10.0)
        >>> r.success, r.reached_top, r.scrambling_time, r.time
        (True, True, 0.5, 2.0)
        >>> box_trial_outcome(course, base[:2], feet[:2], contact[:2], fell=True, final_goal_reached=False,
        ...                   dt=0.5, time_limit=10.0).reached_top
        False
    """
    if base_pos.ndim != 2 or base_pos.shape[-1] != 3 or base_pos.shape[0] == 0:
        raise ValueError(f"base_pos must be (T, 3) with T >= 1, got {tuple(base_pos.shape)}")
    steps = base_pos.shape[0]
    if foot_pos.shape != (steps, 4, 3):
        raise ValueError(f"foot_pos must be ({steps}, 4, 3) like base_pos, got {tuple(foot_pos.shape)}")
    if foot_contact.shape != (steps, 4):
        raise ValueError(f"foot_contact must be ({steps}, 4) like base_pos, got {tuple(foot_contact.shape)}")
    if not (dt > 0 and math.isfinite(dt)) or not (time_limit > 0 and math.isfinite(time_limit)):
        raise ValueError(f"dt and time_limit must be finite and > 0, got {dt} and {time_limit}")
    duration = steps * dt
    if duration > time_limit + 0.5 * dt:
        raise ValueError(f"the trace holds {steps} steps ({duration:g} s), longer than time_limit {time_limit:g} s")
    x_min, x_max, y_min, y_max, top_z = course.box_extent
    feet = foot_pos.detach().double().cpu()
    fx, fy, fz = feet[..., 0], feet[..., 1], feet[..., 2]
    contact = foot_contact.detach().bool().cpu()

    at_box = ((fx >= x_min - FACE_MARGIN) & (fx <= x_max + FACE_MARGIN)
              & (fy >= y_min - FACE_MARGIN) & (fy <= y_max + FACE_MARGIN))
    lifted = fz > go2.FOOT_RADIUS + LIFT_MARGIN
    touch = (contact & at_box & lifted).any(-1)  # (T,)
    top_height = top_z + go2.FOOT_RADIUS - TOP_MARGIN
    on_top = (fx >= x_min) & (fx <= x_max) & (fy >= y_min) & (fy <= y_max) & (fz >= top_height)
    all_on_top = on_top.all(-1)
    down_far = (fx > x_max).all(-1) & (fz < top_height).all(-1) & (base_pos.detach().double().cpu()[:, 0] > x_max)

    topped = _first(all_on_top)
    scrambling_time = None
    dismounted = False
    if topped is not None:
        first_touch = _first(touch[: topped + 1])
        start = topped if first_touch is None else first_touch
        scrambling_time = (topped - start) * dt
        dismounted = bool(down_far[topped + 1 :].any())
    success = (not fell) and topped is not None and dismounted and bool(final_goal_reached)
    return BoxTrialResult(success=success, fell=bool(fell), scrambling_time=scrambling_time, time=duration,
                          reached_top=topped is not None)


def success_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate (Wilson 1927), which stays in [0, 1] and is not empty at 0 or n of n.

    Args:
        successes: trials that succeeded, ``0 <= successes <= trials``.
        trials: trials run, ``>= 1``.
        confidence: the interval's coverage, in (0, 1).

    Returns:
        ``(low, high)``.

    Raises:
        ValueError: counts or confidence out of range.

    Examples:
        >>> low, high = success_interval(0, 20)
        >>> low, round(high, 3)
        (0.0, 0.161)
        >>> [round(v, 3) for v in success_interval(10, 20)]
        [0.299, 0.701]
    """
    for name, value in (("successes", successes), ("trials", trials)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need trials >= 1 and 0 <= successes <= trials, got {successes} of {trials}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    # exactly 0 (n of n: 1) at the ends, where the formula leaves float rounding
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high
