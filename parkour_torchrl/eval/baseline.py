"""Reference figures of an untrained policy, to judge a learning curve against."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from parkour_torchrl.utils.metrics import curriculum_metrics, mean_metrics, rollout_metrics


def _device_of(td: TensorDictBase) -> torch.device | None:
    """Where ``td``'s tensors live: its device, or that of its first tensor when it has none.

    A ``TransformedEnv``'s tensordicts carry no device (``td.device is None``) even on a
    CUDA env: an action made on the default device would be copied to the env every step.
    """
    if td.device is not None:
        return td.device
    for value in td.values(include_nested=True, leaves_only=True):
        if isinstance(value, torch.Tensor):
            return value.device
    return None


def gaussian_random_policy(std: float = 1.0, generator: torch.Generator | None = None) -> Callable:
    """A policy writing ``action ~ N(0, std^2)`` per element, clipped to the env's bounds by the env.

    With ``std=1`` this is the action distribution of the PPO teacher before its first
    update (zero mean, EP's initial std 1.0), which is what "a random policy" means for
    the learning curves. TorchRL's ``RandomPolicy`` draws uniformly inside the action
    spec instead, i.e. over +-4.8 here: far more violent than any policy PPO starts from.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> policy = gaussian_random_policy(std=0.5, generator=torch.Generator().manual_seed(0))
        >>> policy(TensorDict({}, [3]))["action"].shape
        torch.Size([3, 12])
    """
    if not std > 0:
        raise ValueError(f"std must be > 0, got {std}")
    from parkour_torchrl import layout

    def policy(td: TensorDictBase) -> TensorDictBase:
        shape = (*td.batch_size, layout.ACTION_DIM)
        td.set("action", std * torch.randn(shape, generator=generator, device=_device_of(td)))
        return td

    return policy


def zero_action_policy() -> Callable:
    """A policy writing ``action = 0``: a standing robot, the reference a locomotion policy must beat.

    Zero actions are joint targets at the default pose (``q_default + 0.25 * 0``), which
    the PD law holds: the robot stands where it spawned, so it walks nowhere (a few cm of
    settling) and on the easy rows it seldom falls (on the small grid's row 0, 1 of 128
    robots in 10 s, with the reset joint noise of EP's ``_reset_dofs``; measured 2026-12-15).

    Examples:
        >>> from tensordict import TensorDict
        >>> zero_action_policy()(TensorDict({}, [3]))["action"].abs().sum().item()
        0.0
    """
    from parkour_torchrl import layout

    def policy(td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.zeros(*td.batch_size, layout.ACTION_DIM, device=_device_of(td)))
        return td

    return policy


def random_policy_metrics(
    env: EnvBase,
    *,
    iterations: int,
    steps_per_env: int,
    std: float = 1.0,
    seed: int = 0,
) -> dict[str, float]:
    """Mean per-iteration metrics (those the PPO recipe logs) of a Gaussian random policy.

    Runs ``iterations`` rollouts of ``steps_per_env`` steps each, continuing episodes
    across rollouts as a collector does, and averages :func:`rollout_metrics` and the
    curriculum's terrain levels over them.

    Args:
        env: the env wrapped as in training (e.g. with ``teacher_env_transforms()``,
            whose ``RewardSum``/``StepCounter`` give the episode return and length).
        iterations: number of rollouts.
        steps_per_env: policy steps per env in each rollout.
        std: the policy's action std.
        seed: seeds the action noise.

    Returns:
        ``{metric: mean over iterations}``, with the same names as the training logs.
    """
    if iterations < 1 or steps_per_env < 1:
        raise ValueError(f"iterations and steps_per_env must be >= 1, got {iterations} and {steps_per_env}")
    policy = gaussian_random_policy(std, torch.Generator(device=env.device).manual_seed(seed))
    frames = env.batch_size.numel() * steps_per_env
    # The collector, as in training: episodes run on across batches, resets are partial.
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames * iterations)
    history = []
    for batch in collector:
        metrics = rollout_metrics(batch)
        metrics.update(curriculum_metrics(env))
        history.append(metrics)
    collector.shutdown()
    return mean_metrics(history)
