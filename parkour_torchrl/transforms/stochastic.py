"""Shared machinery of the stochastic (sim-to-real) transforms.

TorchRL transforms are ``nn.Module``s and :class:`~torchrl.envs.TransformedEnv`
calls ``eval()`` on every transform it receives, so the train/eval flag of
``nn.Module`` cannot be what switches the noise: it would be off inside every
env. Noise here is governed by a separate public flag, :attr:`noise_enabled`,
which :func:`disable_noise` flips for a whole stack of transforms at once.

Each stochastic transform draws from its own :class:`torch.Generator` (one per
device, created lazily), so seeding it with :meth:`StochasticTransform.set_seed`
makes a rollout repeat exactly without touching torch's global RNG. An unseeded
transform seeds its generator from torch's global RNG on first use; inside
``ParallelEnv`` workers (fresh processes, all with torch's default seed) call
``env.set_seed`` before the first reset (TorchRL then seeds each worker's global
RNG differently) or seed the transforms in the env factory, or every worker
draws the same noise.

The streams are part of each transform's ``state_dict`` (``get_extra_state``: the seed
and every device's generator state), so ``env.state_dict()`` of a ``TransformedEnv``
saves the noise where it is and ``env.load_state_dict(...)`` resumes it, draw for draw.

With a ``ParallelEnv``, put the stochastic transforms on a ``TransformedEnv``
around it (``TransformedEnv(ParallelEnv(n, make_env), ObservationNoise.paper())``):
:func:`disable_noise`, :func:`set_noise_seed` and :func:`stochastic_transforms` reach
those, and raise only when a worker's own env holds stochastic transforms, which
live in the worker's process where no function of this one can switch them.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import ObservationTransform, Transform

from parkour_torchrl._attributes import set_attribute
from parkour_torchrl._parallel import worker_env_strings

__all__ = [
    "ApplyOnResetMixin",
    "StochasticTransform",
    "disable_noise",
    "set_noise_seed",
    "stochastic_transforms",
]

# Generators are seeded with 63-bit integers (torch.Generator.manual_seed accepts them).
_MAX_SEED = 2**63 - 1


def present_entries(transform: Transform, tensordict: TensorDictBase) -> Iterator[tuple[int, object, object, torch.Tensor]]:
    """``(index, in_key, out_key, value)`` for each of ``transform``'s in_keys found in ``tensordict``.

    A missing key is skipped while the transform tolerates missing keys (as on reset,
    see :class:`ApplyOnResetMixin`), else it raises ``KeyError`` naming the key.
    """
    for index, (in_key, out_key) in enumerate(zip(transform.in_keys, transform.out_keys)):
        value = tensordict.get(in_key, None)
        if value is None:
            if transform.missing_tolerance:
                continue
            raise KeyError(f"{transform}: {in_key!r} not found in {tensordict}")
        yield index, in_key, out_key, value


class ApplyOnResetMixin:
    """Makes a transform apply on ``reset`` exactly as it does on ``step``.

    TorchRL's observation transforms (``Resize``, ``ClipTransform``,
    ``ObservationNorm``) re-run ``_call`` on the reset tensordict with missing
    keys tolerated; this mixin does the same through the public
    ``set_missing_tolerance`` API.
    """

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        previous = self.missing_tolerance
        self.set_missing_tolerance(True)
        try:
            return self._call(tensordict_reset)
        finally:
            self.set_missing_tolerance(previous)


class StochasticTransform(ApplyOnResetMixin, ObservationTransform):
    """Base class of observation transforms that draw random numbers.

    Subclasses draw every random number through :meth:`generator` and check
    :attr:`noise_enabled`; when it is ``False`` they must return their input
    unchanged (values, not necessarily the same tensor object).

    Attributes:
        noise_enabled (bool): whether the transform perturbs its input. ``True``
            on construction, and unaffected by ``train()``/``eval()``.

    Args:
        in_keys: the entries to read.
        out_keys: the entries to write; defaults to ``in_keys``.
        seed: optional seed of the transform's generator (see :meth:`set_seed`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from parkour_torchrl.transforms import ObservationNoise
        >>> t = ObservationNoise(in_keys=["obs"], std=1.0).eval()
        >>> t.noise_enabled  # eval() does not switch noise off
        True
        >>> t.set_seed(0)
        >>> a = t(TensorDict(obs=torch.zeros(3)))["obs"]
        >>> t.set_seed(0)
        >>> torch.equal(a, t(TensorDict(obs=torch.zeros(3)))["obs"])
        True
    """

    def __init__(
        self,
        in_keys: Sequence | None = None,
        out_keys: Sequence | None = None,
        *,
        seed: int | None = None,
    ) -> None:
        if out_keys is None and in_keys is not None:
            out_keys = copy.copy(in_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if len(self.in_keys) != len(self.out_keys):
            raise ValueError(
                f"out_keys must have one entry per in_key; got in_keys={self.in_keys} and out_keys={self.out_keys}"
            )
        self.noise_enabled = True
        # Plain dict (not a buffer): generators are not tensors; keyed by device string.
        self.__dict__["_generators"] = {}
        self.__dict__["_seed"] = None
        if seed is not None:
            self.set_seed(seed)

    def set_seed(self, seed: int | None) -> None:
        """Reseeds the transform's random streams.

        Args:
            seed: a non-negative integer, or ``None`` to draw the seed from torch's
                global RNG the next time a random number is needed (so that
                ``torch.manual_seed`` alone also makes runs repeat).

        Examples:
            >>> from parkour_torchrl.transforms import FootContactFlip
            >>> FootContactFlip().set_seed(3)
        """
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= _MAX_SEED:
                raise ValueError(f"seed must be an integer in [0, 2**63 - 1] or None, got {seed!r}")
        self.__dict__["_seed"] = seed
        self.__dict__["_generators"] = {}

    def enable_noise(self, mode: bool = True) -> StochasticTransform:
        """Switches the noise on (``mode=True``) or off; returns ``self``.

        Examples:
            >>> from parkour_torchrl.transforms import FootContactFlip
            >>> FootContactFlip().enable_noise(False).noise_enabled
            False
        """
        self.noise_enabled = bool(mode)
        return self

    def generator(self, device: torch.device | str) -> torch.Generator:
        """The transform's generator for ``device``, created (and seeded) on first use."""
        device = torch.device(device)
        key = str(device)
        generators = self.__dict__["_generators"]
        gen = generators.get(key)
        if gen is None:
            seed = self.__dict__["_seed"]
            if seed is None:
                seed = int(torch.randint(0, _MAX_SEED, (), dtype=torch.int64))
                # Remember it so that every device stream of this transform is derived
                # from one seed, like an explicit set_seed would do.
                self.__dict__["_seed"] = seed
            gen = torch.Generator(device=device)
            gen.manual_seed(seed)
            generators[key] = gen
        return gen

    def get_extra_state(self) -> dict:
        """The random streams, for ``state_dict``: the seed and each device's generator state.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from parkour_torchrl.transforms import ObservationNoise
            >>> noise = ObservationNoise(in_keys=["a"], std=1.0, seed=0)
            >>> _ = noise(TensorDict(a=torch.zeros(3)))
            >>> saved = noise.state_dict()
            >>> first = noise(TensorDict(a=torch.zeros(3)))["a"]
            >>> _ = noise.load_state_dict(saved)
            >>> torch.equal(noise(TensorDict(a=torch.zeros(3)))["a"], first)
            True
        """
        generators = self.__dict__["_generators"]
        return {"seed": self.__dict__["_seed"], "generators": {key: gen.get_state() for key, gen in generators.items()}}

    def set_extra_state(self, state: dict) -> None:
        """Restores the random streams saved by :meth:`get_extra_state`."""
        if not isinstance(state, dict) or set(state) != {"seed", "generators"}:
            raise ValueError(f"{type(self).__name__}: expected extra state with keys 'seed' and 'generators', got {state!r}")
        generators = {}
        for key, gen_state in state["generators"].items():
            try:
                gen = torch.Generator(device=torch.device(key))
            except RuntimeError as err:
                raise ValueError(f"{type(self).__name__}: the saved noise stream of device {key!r} cannot be "
                                 f"restored on this machine ({err})") from None
            gen.set_state(gen_state.cpu())
            generators[key] = gen
        self.__dict__["_seed"] = state["seed"]
        self.__dict__["_generators"] = generators

    def clone(self) -> StochasticTransform:
        # Transform.clone copies __dict__ shallowly: without this the copy would
        # share (and advance) the original's generators.
        self_copy = super().clone()
        self_copy.__dict__["_generators"] = copy.deepcopy(self.__dict__["_generators"])
        return self_copy

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Outside an env (e.g. on replay-buffer samples) apply the same per-key logic.
        return self._call(tensordict)

    def extra_repr(self) -> str:
        return f"in_keys={self.in_keys}, out_keys={self.out_keys}, noise_enabled={self.noise_enabled}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.extra_repr()})"


def _iter_stochastic(obj: object, seen: set[int]) -> Iterator[StochasticTransform]:
    # `seen` holds the ids of visited envs and of transforms already yielded.
    if isinstance(obj, EnvBase):
        if id(obj) in seen:
            return
        seen.add(id(obj))
    if isinstance(obj, TransformedEnv):
        # The base env's own transforms (a nested TransformedEnv) apply first.
        yield from _iter_stochastic(obj.base_env, seen)
        yield from _iter_stochastic(obj.transform, seen)
    elif isinstance(obj, ParallelEnv):
        held = _stochastic_names_in_workers(obj)
        if held:
            raise ValueError(
                f"the ParallelEnv's workers hold stochastic transforms ({', '.join(held)}) that live in other "
                "processes, out of reach of disable_noise/set_noise_seed/stochastic_transforms; build the workers "
                "without them and append them to a TransformedEnv around the ParallelEnv instead"
            )
    elif isinstance(obj, SerialEnv):
        for env in getattr(obj, "_envs", None) or []:
            yield from _iter_stochastic(env, seen)
    elif isinstance(obj, Transform):
        # Compose (and any transform holding sub-transforms) registers them as modules.
        for module in obj.modules():
            if isinstance(module, StochasticTransform) and id(module) not in seen:
                seen.add(id(module))
                yield module
    elif isinstance(obj, EnvBase):
        return
    elif isinstance(obj, nn.Module):
        for module in obj.modules():
            if isinstance(module, StochasticTransform) and id(module) not in seen:
                seen.add(id(module))
                yield module
    else:
        raise ValueError(
            f"expected a TorchRL env, a Transform or an nn.Module holding transforms, got {type(obj).__name__}"
        )


def _stochastic_names_in_workers(env: ParallelEnv) -> list[str]:
    # The workers' env strings list their transforms by class name: enough to tell
    # whether any is stochastic.
    env_strs = " ".join(worker_env_strings(env))
    names, stack = set(), [StochasticTransform]
    while stack:
        cls = stack.pop()
        stack.extend(cls.__subclasses__())
        if cls is not StochasticTransform and f"{cls.__name__}(" in env_strs:
            names.add(cls.__name__)
    return sorted(names)


def stochastic_transforms(env_or_transform: EnvBase | Transform | nn.Module) -> list[StochasticTransform]:
    """Every :class:`StochasticTransform` in an env or transform stack, in the order they apply.

    Looks through ``TransformedEnv`` (and its base env, if that is itself a
    ``TransformedEnv``), ``Compose`` at any depth, and the sub-envs of a started
    ``SerialEnv``. A ``ParallelEnv`` contributes nothing, as long as its workers'
    envs hold no stochastic transform: theirs live in other processes, and
    ``ValueError`` says so.

    Args:
        env_or_transform: the env, transform or module to search.

    Examples:
        >>> from torchrl.envs import Compose, StepCounter
        >>> from parkour_torchrl.transforms import FootContactFlip, ObservationNoise
        >>> stack = Compose(ObservationNoise.paper(), StepCounter(), FootContactFlip())
        >>> [type(t).__name__ for t in stochastic_transforms(stack)]
        ['ObservationNoise', 'FootContactFlip']
    """
    return list(_iter_stochastic(env_or_transform, set()))


@contextlib.contextmanager
def disable_noise(env_or_transform: EnvBase | Transform | nn.Module) -> Iterator[list[StochasticTransform]]:
    """Context manager that switches off every stochastic transform in a stack.

    Inside the block every :class:`StochasticTransform` found by
    :func:`stochastic_transforms` returns its input unchanged (observation noise,
    contact flips, depth contour and rectangle artifacts, random blur);
    deterministic steps (clip, crop, resize, normalise, CatFrames, ...) still
    apply. Each transform's previous :attr:`~StochasticTransform.noise_enabled`
    is restored on exit, even if the block raises.

    Args:
        env_or_transform: a ``TransformedEnv``, ``Compose``, single transform, or
            any ``nn.Module`` holding transforms.

    Yields:
        The list of transforms that were switched off.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from parkour_torchrl.transforms import ObservationNoise, disable_noise
        >>> noise = ObservationNoise(in_keys=["obs"], std=0.1)
        >>> with disable_noise(noise):
        ...     out = noise(TensorDict(obs=torch.ones(4)))["obs"]
        >>> torch.equal(out, torch.ones(4)), noise.noise_enabled
        (True, True)
    """
    found = stochastic_transforms(env_or_transform)
    with set_attribute(found, "noise_enabled", False):
        yield found


def set_noise_seed(env_or_transform: EnvBase | Transform | nn.Module, seed: int) -> list[StochasticTransform]:
    """Seeds every stochastic transform in a stack, each with its own derived seed.

    ``TransformedEnv.set_seed`` only seeds the base env; call this too so that a
    seeded rollout (env dynamics and observation noise) repeats exactly. The
    transforms get distinct seeds drawn from ``torch.Generator().manual_seed(seed)``
    in the order they apply, so two transforms never share a random stream.

    Args:
        env_or_transform: the env or transform stack.
        seed: a non-negative integer.

    Returns:
        The transforms that were seeded.

    Examples:
        >>> from torchrl.envs import Compose
        >>> from parkour_torchrl.transforms import FootContactFlip, ObservationNoise
        >>> len(set_noise_seed(Compose(ObservationNoise.paper(), FootContactFlip()), 0))
        2
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= _MAX_SEED:
        raise ValueError(f"seed must be an integer in [0, 2**63 - 1], got {seed!r}")
    found = stochastic_transforms(env_or_transform)
    seeds = torch.randint(0, _MAX_SEED, (len(found),), generator=torch.Generator().manual_seed(seed))
    for t, s in zip(found, seeds.tolist()):
        t.set_seed(int(s))
    return found
