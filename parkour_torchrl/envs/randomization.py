"""Per-environment domain randomisation (paper Table II; EP ``legged_robot.py``, ``_process_rigid_shape_props``, ``_process_rigid_body_props``).

:class:`Randomization` holds the ranges; :func:`sample_randomization` draws one value
set per environment; :class:`RandomizationWriter` writes a set into the backend's
per-environment model fields (the friction of every robot collision geom, base COM
and mass, PD gains). The sampled values are what ``priv_phys`` reports.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, fields

import torch

from parkour_torchrl import layout
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.sim.ops import index_as_slice
from parkour_torchrl.utils.config import non_negative_number, optional, positive_number, require


def _check_range(name: str, value, low_bound: float | None = None) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"randomization.{name} must be a (low, high) pair, got {value!r}") from None
    if not lo <= hi:
        raise ValueError(f"randomization.{name} must have low <= high, got {value!r}")
    if low_bound is not None and lo < low_bound:
        raise ValueError(f"randomization.{name} must be >= {low_bound}, got {value!r}")
    return lo, hi


@dataclass
class Randomization:
    """Uniform ranges ``(low, high)`` of the per-environment randomisation.

    Set ``low == high`` to fix a value. Defaults are the paper's Table II.

    Attributes:
        friction: sliding friction coefficient of every robot collision geom (base,
            thighs, calves, feet; EP randomises the friction of every robot shape).
        com_offset: base COM offset per axis (m).
        added_mass: mass added to the base (kg).
        kp_strength: per-joint factor s_p on Kp.
        kd_strength: per-joint factor s_d on Kd.
        command_vel: forward-velocity command (m/s).
        push_interval_s: push the base every this many seconds (None: no pushes).
        push_vel_xy: pushes set the base xy velocity to u[-v, v] (m/s).

    Examples:
        >>> Randomization(friction=(1.0, 1.0)).friction
        (1.0, 1.0)
        >>> Randomization(added_mass=(3.0, 0.0))
        Traceback (most recent call last):
        ...
        ValueError: randomization.added_mass must have low <= high, got (3.0, 0.0)
    """

    friction: tuple[float, float] = (0.6, 2.0)
    com_offset: tuple[float, float] = (-0.2, 0.2)
    added_mass: tuple[float, float] = (0.0, 3.0)
    kp_strength: tuple[float, float] = (0.8, 1.2)
    kd_strength: tuple[float, float] = (0.8, 1.2)
    command_vel: tuple[float, float] = (0.3, 0.8)
    push_interval_s: float | None = 8.0
    push_vel_xy: float = 0.5

    def __post_init__(self):
        self.friction = _check_range("friction", self.friction, 0.0)
        self.com_offset = _check_range("com_offset", self.com_offset)
        self.added_mass = _check_range("added_mass", self.added_mass, -go2.BASE_MASS + 1e-3)
        self.kp_strength = _check_range("kp_strength", self.kp_strength, 0.0)
        self.kd_strength = _check_range("kd_strength", self.kd_strength, 0.0)
        self.command_vel = _check_range("command_vel", self.command_vel, 1e-3)
        require("randomization.push_interval_s", self.push_interval_s, optional(positive_number))
        require("randomization.push_vel_xy", self.push_vel_xy, non_negative_number)

    @classmethod
    def from_dict(cls, cfg: "Randomization | dict | None") -> "Randomization":
        """Build from a (possibly partial) dict, rejecting unknown keys with a ValueError."""
        if cfg is None:
            return cls()
        if isinstance(cfg, cls):
            return cfg
        known = {f.name for f in fields(cls)}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"randomization: unknown keys {sorted(unknown)}; expected some of {sorted(known)}")
        return cls(**dict(cfg))

    def to_dict(self) -> dict:
        return asdict(self)


# Drawn in e_phys order (so priv_phys is a view of the draw), then the command.
_SAMPLED: tuple[tuple[str, int], ...] = (*layout.PRIV_PHYS_LAYOUT, ("command_vel", 1))


def _bounds(cfg: Randomization) -> tuple[torch.Tensor, torch.Tensor]:
    return _bounds_of(tuple(tuple(getattr(cfg, name)) for name, _ in _SAMPLED))


@functools.lru_cache(maxsize=16)
def _bounds_of(ranges: tuple[tuple[float, float], ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-column low and high bounds, built once per set of ranges (read-only: they are shared)."""
    lo, hi = [], []
    for (low, high), (_, width) in zip(ranges, _SAMPLED):
        lo += [low] * width
        hi += [high] * width
    return torch.tensor(lo, dtype=torch.float64), torch.tensor(hi, dtype=torch.float64)


def sample_randomization(num: int, cfg: Randomization, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """Draw ``num`` parameter sets, all from one uniform draw (a few ops per reset).

    Returns:
        ``com_offset`` (num, 3), ``added_mass`` (num,), ``friction`` (num,),
        ``kp_strength`` (num, 12), ``kd_strength`` (num, 12), ``command_vel`` (num,),
        and ``priv_phys`` (num, 29): the first five, packed in ``layout.PRIV_PHYS_LAYOUT``
        order.

    Examples:
        >>> import torch
        >>> p = sample_randomization(5, Randomization(), torch.Generator().manual_seed(0))
        >>> bool(((p["friction"] >= 0.6) & (p["friction"] <= 2.0)).all()), tuple(p["kp_strength"].shape)
        (True, (5, 12))
        >>> torch.equal(p["priv_phys"][:, 4], p["friction"])
        True
    """
    lo, hi = _bounds(cfg)
    values = torch.addcmul(lo, hi - lo, torch.rand(num, lo.numel(), generator=generator, dtype=torch.float64))
    out, start = {}, 0
    for name, width in _SAMPLED:
        part = values[:, start : start + width]
        out[name] = part if width > 1 else part[:, 0]
        start += width
    out["priv_phys"] = values[:, : start - 1]  # every sampled value but the command
    return out


class RandomizationWriter:
    """Writes sampled parameters into a backend's per-environment model fields.

    The PD law lives in the actuators (see :mod:`parkour_torchrl.robots.go2_model`):
    ``gainprm[0] = s_p*Kp``, ``biasprm[1] = -s_p*Kp``, ``biasprm[2] = -s_d*Kd``.
    Masses and COMs feed ``mj_setConst`` (constraint regularisation, subtree masses),
    so the writer refreshes the constants of the environments whose mass or COM it
    changed.

    Args:
        sim: the backend.
        indices: the model's :class:`Go2Indices`.
    """

    #: The MjModel fields it writes per environment (a backend must hold them per env).
    FIELDS: tuple[str, ...] = ("actuator_gainprm", "actuator_biasprm", "geom_friction", "body_mass", "body_ipos")

    def __init__(self, sim: SimBackend, indices: Go2Indices):
        self.sim = sim
        model = sim.model
        self._base = indices.base_body
        # Basic slices where the ids are evenly spaced (cheap), else index tensors.
        # Every robot collision geom, not only the feet: the robot geoms outrank the
        # terrain, so their friction is that of every contact the robot makes.
        self._geoms = index_as_slice(indices.collision_geoms) or torch.as_tensor(indices.collision_geoms, dtype=torch.long)
        self._act = index_as_slice(indices.actuators) or torch.as_tensor(indices.actuators, dtype=torch.long)
        # in the backend's precision, on its device: the comparison with the current
        # mass/COM below must see the values as the backend stores them
        on_sim = {"dtype": sim.dtype, "device": sim.device}
        self._base_mass = torch.as_tensor(float(model.body_mass[self._base]), **on_sim)
        self._base_ipos = torch.as_tensor(model.body_ipos[self._base].copy(), **on_sim)
        self._kp = torch.as_tensor(model.actuator_gainprm[indices.actuators, 0].copy(), **on_sim)
        self._kd = torch.as_tensor(-model.actuator_biasprm[indices.actuators, 2].copy(), **on_sim)
        if not isinstance(self._geoms, slice):
            self._geoms = self._geoms.to(sim.device)
        if not isinstance(self._act, slice):
            self._act = self._act.to(sim.device)
        self._gainprm = sim.model_field("actuator_gainprm")
        self._biasprm = sim.model_field("actuator_biasprm")
        self._friction = sim.model_field("geom_friction")
        self._mass = sim.model_field("body_mass")
        self._ipos = sim.model_field("body_ipos")

    def write(self, env_ids: torch.Tensor, params: dict[str, torch.Tensor], refresh: bool = True) -> torch.Tensor:
        """Write ``params`` (rows matching ``env_ids``) and refresh those envs' constants.

        Args:
            env_ids: the environments, a sorted long tensor.
            params: from :func:`sample_randomization`, one row per environment.
            refresh: run ``mj_setConst`` for the environments whose mass or COM changed.
                With ``False`` the caller must call ``sim.refresh_constants`` on the
                returned ids before the next forward or step (the env does so once its
                reset's state writes are done, right before its forward when it runs one,
                so that both MuJoCo calls share one wake-up of the simulation threads).

        Returns:
            The ids whose constants need (or got) a refresh.
        """
        on_sim = {"dtype": self._kp.dtype, "device": self._kp.device}
        params = {name: value.to(**on_sim) for name, value in params.items()}
        env_ids = env_ids.to(self._kp.device)
        ids = env_ids if isinstance(self._act, slice) else env_ids[:, None]
        kp = self._kp * params["kp_strength"]
        kd = self._kd * params["kd_strength"]
        self._gainprm[ids, self._act, 0] = kp
        self._biasprm[ids, self._act, 1] = -kp
        self._biasprm[ids, self._act, 2] = -kd
        geom_ids = env_ids if isinstance(self._geoms, slice) else env_ids[:, None]
        self._friction[geom_ids, self._geoms, 0] = params["friction"][:, None]
        mass = self._base_mass + params["added_mass"]
        ipos = self._base_ipos + params["com_offset"]
        # mj_setConst (~0.5 ms a call, most of a partial reset's MuJoCo time) derives
        # only mass- and COM-dependent constants: skip it for envs whose mass and COM
        # are what they already were (fixed ranges), the gains need no refresh.
        changed = (self._mass[env_ids, self._base] != mass) | (self._ipos[env_ids, self._base] != ipos).any(dim=-1)
        self._mass[env_ids, self._base] = mass
        self._ipos[env_ids, self._base] = ipos
        stale = env_ids if bool(changed.all()) else env_ids[changed]
        if refresh and stale.numel():
            self.sim.refresh_constants(stale)
        return stale
