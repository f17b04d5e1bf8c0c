"""Proprioceptive observation noise (paper Table II): Gaussian noise and contact flips."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase, unravel_key
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded

from parkour_torchrl import layout
from parkour_torchrl.transforms.stochastic import StochasticTransform, present_entries

__all__ = ["FootContactFlip", "ObservationNoise"]

StdLike = float | torch.Tensor | Sequence[float]


def _prefixed(prefix: NestedKey, name: str) -> tuple[str, ...]:
    prefix = unravel_key(prefix)
    return (*prefix, name) if isinstance(prefix, tuple) else (prefix, name)


def _check_keys_in_spec(transform: StochasticTransform, observation_spec: Composite) -> None:
    keys = set(observation_spec.keys(True, True))
    for key in transform.in_keys:
        if key not in keys:
            raise KeyError(f"{type(transform).__name__}: in_key {key!r} is not in the observation spec")


class ObservationNoise(StochasticTransform):
    """Additive zero-mean Gaussian noise on observation entries.

    ``out = obs + std * N(0, 1)``, one draw per element and per call (``reset``
    and every ``step``). Writing to ``out_keys`` different from ``in_keys``
    keeps the clean values beside the noisy ones (the critic reads the former,
    the actor the latter).

    Args:
        in_keys: the entries to perturb (nested keys as tuples).
        out_keys: where to write the noisy values; defaults to ``in_keys``.
        std: the noise standard deviation, in the units of the observation. One
            of: a number or tensor used for every key; a sequence with one number
            or tensor per key; a mapping from key to number or tensor. A tensor
            gives one std per element and must broadcast to the entry's
            trailing shape. Every value must be finite and non-negative.
        seed: optional seed of the transform's own generator.

    Raises:
        ValueError: negative or non-finite ``std``, a ``std`` sequence whose
            length differs from ``in_keys``, or a mapping missing a key.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.testing.mocking_classes import ContinuousActionVecMockEnv
        >>> env = TransformedEnv(
        ...     ContinuousActionVecMockEnv(),
        ...     ObservationNoise(in_keys=["observation"], out_keys=["noisy_observation"], std=0.1),
        ... )
        >>> td = env.rollout(3)
        >>> td["noisy_observation"].shape == td["observation"].shape
        True
        >>> bool((td["noisy_observation"] != td["observation"]).any())
        True
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey],
        out_keys: Sequence[NestedKey] | None = None,
        std: StdLike | Mapping[NestedKey, float | torch.Tensor] = 1.0,
        *,
        seed: int | None = None,
    ) -> None:
        if in_keys is None or (not isinstance(in_keys, (str, tuple)) and len(in_keys) == 0):
            raise ValueError("in_keys must name at least one entry to perturb")
        super().__init__(in_keys=in_keys, out_keys=out_keys, seed=seed)
        for i, value in enumerate(self._stds_per_key(std)):
            self.register_buffer(f"_std_{i}", value)

    def _stds_per_key(self, std) -> list[torch.Tensor]:
        keys = self.in_keys
        if isinstance(std, Mapping):
            given = {unravel_key(k): v for k, v in std.items()}
            missing = [k for k in keys if k not in given]
            extra = [k for k in given if k not in keys]
            if missing or extra:
                raise ValueError(f"std mapping must have exactly the in_keys; missing {missing}, unexpected {extra}")
            values = [given[k] for k in keys]
        elif isinstance(std, (list, tuple)):
            if len(std) != len(keys):
                raise ValueError(f"std has {len(std)} entries but there are {len(keys)} in_keys ({keys})")
            values = list(std)
        else:
            values = [std] * len(keys)
        stds = []
        for key, value in zip(keys, values):
            value = torch.as_tensor(value, dtype=torch.get_default_dtype()).detach().clone()
            if not torch.isfinite(value).all() or (value < 0).any():
                raise ValueError(f"std for {key!r} must be finite and >= 0, got {value.tolist()}")
            stds.append(value)
        return stds

    @property
    def stds(self) -> dict[NestedKey, torch.Tensor]:
        """The standard deviation used for each in_key."""
        return {key: getattr(self, f"_std_{i}") for i, key in enumerate(self.in_keys)}

    @classmethod
    def paper(
        cls,
        in_prefix: NestedKey = layout.PROPRIO_KEY,
        out_prefix: NestedKey | None = None,
        *,
        seed: int | None = None,
    ) -> ObservationNoise:
        """The observation noise of paper Table II, in observation units.

        Table II gives the std in physical units (``layout.PAPER_NOISE_STD``:
        rotation 0.025 rad, joint_pos 0.01 rad, joint_vel 1.5 rad/s, ang_vel
        0.2 rad/s). The env writes scaled observations (``layout.PROPRIO_SCALES``:
        ang_vel x 0.25, joint_vel x 0.05), so the std applied here is the
        physical std times the component's scale: ang_vel 0.05, rotation 0.025,
        joint_pos 0.01, joint_vel 0.075.

        Args:
            in_prefix: the nested TensorDict holding the proprio components.
            out_prefix: where to write the noisy components; defaults to
                ``in_prefix`` (noise in place).
            seed: optional generator seed.

        Examples:
            >>> noise = ObservationNoise.paper()
            >>> {k[1]: round(float(v), 4) for k, v in noise.stds.items()}
            {'ang_vel': 0.05, 'rotation': 0.025, 'joint_pos': 0.01, 'joint_vel': 0.075}
        """
        names = [name for name in layout.PROPRIO_KEYS if name in layout.PAPER_NOISE_STD]
        in_keys = [_prefixed(in_prefix, name) for name in names]
        out_keys = None if out_prefix is None else [_prefixed(out_prefix, name) for name in names]
        std = [layout.PAPER_NOISE_STD[name] * layout.PROPRIO_SCALES[name] for name in names]
        return cls(in_keys=in_keys, out_keys=out_keys, std=std, seed=seed)

    def extra_repr(self) -> str:
        stds = [round(float(v), 6) if v.numel() == 1 else f"tensor{tuple(v.shape)}" for v in self.stds.values()]
        return f"{super().extra_repr()}, std={stds}"

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for i, in_key, out_key, value in present_entries(self, next_tensordict):
            if not value.dtype.is_floating_point:
                raise ValueError(f"ObservationNoise needs floating-point entries; {in_key!r} has dtype {value.dtype}")
            if self.noise_enabled:
                std = getattr(self, f"_std_{i}").to(device=value.device, dtype=value.dtype)
                noise = torch.randn(
                    value.shape, generator=self.generator(value.device), device=value.device, dtype=value.dtype
                )
                value = value + std * noise
            elif out_key != in_key:
                # A distinct tensor, so that in-place edits of one entry never leak into the other.
                value = value.clone()
            next_tensordict.set(out_key, value)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        _check_keys_in_spec(self, observation_spec)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            spec: TensorSpec = observation_spec[in_key]
            # Gaussian noise is unbounded: a Bounded input box does not hold the output.
            if isinstance(spec, Bounded):
                spec = Unbounded(shape=spec.shape, device=spec.device, dtype=spec.dtype)
            else:
                spec = spec.clone()
            observation_spec[out_key] = spec
        return observation_spec


class FootContactFlip(StochasticTransform):
    """Flips each foot-contact flag independently with probability ``prob``.

    Boolean flags are negated. Numeric flags use the two-level encoding
    ``levels = (no_contact, contact)``: a flipped value ``v`` becomes
    ``no_contact + contact - v``; with the env's default ``(-0.5, 0.5)`` that is
    ``-v``. One Bernoulli draw per flag and per call (``reset`` and ``step``).

    Args:
        in_keys: the contact entries; defaults to ``[("proprio", "foot_contact")]``.
        out_keys: where to write the flipped flags; defaults to ``in_keys``.
        prob: flip probability in [0, 1]; defaults to paper Table II
            (``layout.PAPER_CONTACT_FLIP_PROB`` = 0.05).
        levels: the two values of a numeric contact flag.
        seed: optional generator seed.

    Raises:
        ValueError: ``prob`` outside [0, 1] or ``levels`` not two distinct numbers.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> flip = FootContactFlip(in_keys=["contact"], prob=1.0)
        >>> flip(TensorDict(contact=torch.tensor([0.5, -0.5, 0.5, 0.5])))["contact"]
        tensor([-0.5000,  0.5000, -0.5000, -0.5000])
        >>> flip(TensorDict(contact=torch.tensor([True, False])))["contact"]
        tensor([False,  True])
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        prob: float = layout.PAPER_CONTACT_FLIP_PROB,
        *,
        levels: tuple[float, float] = (-0.5, 0.5),
        seed: int | None = None,
    ) -> None:
        if in_keys is None:
            in_keys = [(layout.PROPRIO_KEY, "foot_contact")]
        if isinstance(prob, bool) or not isinstance(prob, (int, float)) or not 0.0 <= prob <= 1.0:
            raise ValueError(f"prob must be a number in [0, 1], got {prob!r}")
        if len(levels) != 2 or not all(math.isfinite(float(v)) for v in levels) or levels[0] == levels[1]:
            raise ValueError(f"levels must be two distinct finite numbers (no_contact, contact), got {levels!r}")
        super().__init__(in_keys=in_keys, out_keys=out_keys, seed=seed)
        self.prob = float(prob)
        self.levels = (float(levels[0]), float(levels[1]))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for _, in_key, out_key, value in present_entries(self, next_tensordict):
            if self.noise_enabled and self.prob > 0.0:
                flip = (
                    torch.rand(value.shape, generator=self.generator(value.device), device=value.device) < self.prob
                )
                if value.dtype == torch.bool:
                    value = value ^ flip
                else:
                    mirrored = (self.levels[0] + self.levels[1]) - value
                    value = torch.where(flip, mirrored.to(value.dtype), value)
            elif out_key != in_key:
                value = value.clone()
            next_tensordict.set(out_key, value)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        _check_keys_in_spec(self, observation_spec)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if out_key != in_key:
                observation_spec[out_key] = observation_spec[in_key].clone()
        return observation_spec

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, prob={self.prob}"
