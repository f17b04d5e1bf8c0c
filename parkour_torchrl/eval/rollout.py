"""The one evaluation loop: a TorchRL env stepped with a policy, every step shown to observers.

:func:`rollout` is what :func:`~parkour_torchrl.eval.evaluate_locomotion` (and through it
the box and terrain benchmarks), :func:`~parkour_torchrl.eval.expert_rollout.record_rollout`
and the in-env box trials of :func:`~parkour_torchrl.eval.box_trials.env_box_trials` run.
An observer sees each step's tensordict (the policy's outputs at the root, the env's
under ``"next"``); what it needs of the simulator (base and foot positions, raw
contacts) it reads from the env's opt-in ``"diagnostics"`` entries
(:mod:`parkour_torchrl.envs.diagnostics`), which :func:`diagnostics_on` switches on for a
block. :func:`evaluation_mode` is the rest of an evaluation's settings: the curriculum
frozen, the noise transforms off, the modules in eval mode, no gradients, the policy's
deterministic action.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from parkour_torchrl._attributes import eval_mode, set_attribute
from parkour_torchrl.envs.diagnostics import DIAGNOSTICS_KEY
from parkour_torchrl.errors import ConfigError

__all__ = ["EvalStep", "diagnostics_on", "evaluation_mode", "parkour_base_env", "rollout"]


@dataclass(frozen=True)
class EvalStep:
    """What an observer of :func:`rollout` is shown after every policy step.

    Attributes:
        step: the policy step, from 1.
        td: the step's tensordict: the policy's outputs at its root (e.g. ``("moe",
            "gates")``), the env's output under ``"next"`` (with ``("next",
            "diagnostics")`` when they are on).
        env: the env stepped (a ``TransformedEnv`` or ``ParkourEnv``; for a render,
            :func:`parkour_base_env` finds the ParkourEnv in it).
        active: (batch,) bool, the envs still in their first episode before this step.
    """

    step: int
    td: TensorDictBase
    env: Any
    active: torch.Tensor

    @property
    def diagnostics(self) -> TensorDictBase:
        """The step's ``("next", "diagnostics")`` entries (:mod:`parkour_torchrl.envs.diagnostics`)."""
        return self.td.get(("next", DIAGNOSTICS_KEY))


def _env_chain(env: EnvBase) -> list[EnvBase]:
    """``env`` and each env it wraps (``base_env``, through every ``TransformedEnv``), outermost first.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> base = ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0)
        >>> [type(e).__name__ for e in _env_chain(TransformedEnv(base))]
        ['TransformedEnv', 'ParkourEnv']
    """
    chain = [env]
    while hasattr(chain[-1], "base_env"):
        chain.append(chain[-1].base_env)
    return chain


def parkour_base_env(env: EnvBase) -> Any:
    """The :class:`~parkour_torchrl.envs.ParkourEnv` inside ``env`` (through any ``TransformedEnv``).

    Raises:
        ConfigError: ``env`` holds no ParkourEnv in this process (a ``ParallelEnv``'s
            envs live in its workers).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.modules.teacher import teacher_env_transforms
        >>> env = TransformedEnv(ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0),
        ...                      teacher_env_transforms(noise=False))
        >>> type(parkour_base_env(env)).__name__
        'ParkourEnv'
    """
    from parkour_torchrl.envs import ParkourEnv

    base = next((inner for inner in _env_chain(env) if isinstance(inner, ParkourEnv)), None)
    if base is None:
        raise ConfigError(
            f"evaluation needs a ParkourEnv, or a TransformedEnv around one, in this process; got {type(env).__name__}"
        )
    return base


@contextlib.contextmanager
def diagnostics_on(env: EnvBase) -> Iterator[None]:
    """The env's ``"diagnostics"`` entries on for the block (in its outputs and specs); its own setting restored after.

    ``env`` is a ParkourEnv or a ``TransformedEnv`` around one; the wrappers' cached
    specs are renewed on the way in and out.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.modules.teacher import teacher_env_transforms
        >>> env = TransformedEnv(ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0),
        ...                      teacher_env_transforms(noise=False))
        >>> with diagnostics_on(env):
        ...     env.reset()["diagnostics", "foot_pos"].shape, "diagnostics" in env.observation_spec.keys()
        (torch.Size([2, 4, 3]), True)
        >>> "diagnostics" in env.observation_spec.keys()
        False
    """
    base, owners = parkour_base_env(env), _env_chain(env)

    def renew() -> None:
        for owner in owners:
            owner.empty_cache()

    try:
        with set_attribute([base], "diagnostics", True):
            renew()
            yield
    finally:
        renew()  # once more with the env's own setting back


@contextlib.contextmanager
def evaluation_mode(env: EnvBase, *modules: Any, noise: bool = False) -> Iterator[None]:
    """An evaluation's settings for the block, each restored after it.

    The ParkourEnv's curriculum frozen (a reset of an env that has walked would ask it
    for a new row), the env's noise transforms off unless ``noise``, each of ``modules``
    (policies, anything else; non-modules are skipped) in eval mode (the MoE's routing
    noise is drawn only in training mode), no gradients, and TorchRL's
    ``ExplorationType.DETERMINISTIC`` (a ``ProbabilisticActor``'s mean action).
    """
    from parkour_torchrl.transforms import disable_noise

    with contextlib.ExitStack() as stack:
        stack.enter_context(set_attribute([parkour_base_env(env)], "curriculum_enabled", False))
        stack.enter_context(contextlib.nullcontext() if noise else disable_noise(env))
        for module in modules:
            stack.enter_context(eval_mode(module))
        stack.enter_context(torch.no_grad())
        stack.enter_context(set_exploration_type(ExplorationType.DETERMINISTIC))
        yield


def rollout(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    td: TensorDictBase,
    max_steps: int,
    *,
    observers: Sequence[Callable[[EvalStep], None]] = (),
    stop_when_done: bool = True,
    progress: bool = False,
    desc: str = "rollout",
) -> int:
    """Steps ``env`` with ``policy`` from ``td`` (a reset's output) and shows every step to ``observers``.

    Each step is ``env.step(policy(td))``; the observers are called in order with an
    :class:`EvalStep`. An env whose episode ends is not reset: it steps on, unobserved
    by :attr:`EvalStep.active`, so that its first episode is its only one. The loop ends
    after ``max_steps`` or, with ``stop_when_done``, once every env's episode has ended.
    It keeps nothing itself (``env.rollout`` would keep every entry of every step): the
    observers keep what they need.

    Args:
        env: any TorchRL env (the observers may need its ``"diagnostics"``).
        policy: reads the env's tensordict, writes ``"action"``.
        td: the first input, the output of ``env.reset()``.
        max_steps: policy steps at most.
        observers: called after every step.
        stop_when_done: stop once every env's episode has ended.
        progress: a tqdm bar over the steps.
        desc: the bar's label.

    Returns:
        The number of steps run.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.eval import zero_action_policy
        >>> env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0, diagnostics=True)
        >>> heights = []
        >>> rollout(env, zero_action_policy(), env.reset(), 3,
        ...         observers=[lambda s: heights.append(s.diagnostics["base_pos"][:, 2])])
        3
        >>> torch.stack(heights).shape
        torch.Size([3, 2])
    """
    from tqdm import tqdm

    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ConfigError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    ended = None
    step = 0
    with tqdm(total=max_steps, desc=desc, dynamic_ncols=True, disable=not progress, leave=False) as bar:
        for step in range(1, max_steps + 1):
            td = env.step(policy(td))
            done = td.get(("next", "done"))
            done = done.reshape(done.shape[: td.batch_dims])
            if ended is None:
                ended = torch.zeros_like(done)
            step_info = EvalStep(step=step, td=td, env=env, active=~ended)
            for observer in observers:
                observer(step_info)
            ended = ended | done
            bar.update(1)
            if stop_when_done and bool(ended.all()):
                break
            td = step_mdp(td)
    return step
