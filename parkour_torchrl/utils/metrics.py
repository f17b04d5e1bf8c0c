"""Per-iteration training metrics computed from a collected batch.

Everything returns plain ``dict[str, float]`` so that any torchrl logger (or a
progress bar) can take it.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDictBase

from parkour_torchrl import layout

GATES_KEY = ("moe", "gates")


def expert_utilisation(gates: torch.Tensor) -> torch.Tensor:
    """Fraction of tokens (policy steps) that route to each expert.

    A token uses an expert when its gate is non-zero (the expert is in its top-k),
    so the fractions sum to ``top_k``, as in the paper's report (least-used expert
    7.7% of steps, others 17-41% with top-4).

    Args:
        gates: ``(..., num_experts)`` gate values.

    Returns:
        ``(num_experts,)`` fractions in [0, 1].

    Examples:
        >>> import torch
        >>> expert_utilisation(torch.tensor([[0.5, 0.5, 0.0], [0.0, 0.3, 0.7]]))
        tensor([0.5000, 1.0000, 0.5000])
    """
    if gates.dim() < 1:
        raise ValueError(f"gates must have an expert dimension, got shape {tuple(gates.shape)}")
    return (gates.detach() > 0).reshape(-1, gates.shape[-1]).float().mean(0)


def terrain_level_metrics(levels: torch.Tensor, num_levels: int | None = None) -> dict[str, float]:
    """Mean, max and distribution (fraction per level) of the envs' terrain levels.

    Examples:
        >>> import torch
        >>> terrain_level_metrics(torch.tensor([0, 0, 1, 3]), num_levels=4)
        {'terrain/mean_level': 1.0, 'terrain/max_level': 3.0, 'terrain/level_0': 0.5, 'terrain/level_1': 0.25, 'terrain/level_2': 0.0, 'terrain/level_3': 0.25}
    """
    levels = torch.as_tensor(levels).detach().reshape(-1).long().cpu()
    n = int(num_levels) if num_levels is not None else int(levels.max()) + 1
    counts = torch.bincount(levels.clamp(0, n - 1), minlength=n).float() / max(levels.numel(), 1)
    out = {"terrain/mean_level": float(levels.float().mean()), "terrain/max_level": float(levels.max())}
    out.update({f"terrain/level_{i}": float(c) for i, c in enumerate(counts)})
    return out


def curriculum_metrics(env) -> dict[str, float]:
    """:func:`terrain_level_metrics` of an env with a ``terrain_levels`` attribute (a ``ParkourEnv``).

    Looks through torchrl ``TransformedEnv`` wrappers; the number of levels is the
    terrain's ``num_rows`` when the env has a terrain grid. Returns ``{}`` for envs
    without a curriculum.
    """
    while not hasattr(env, "terrain_levels") and hasattr(env, "base_env"):
        env = env.base_env
    if not hasattr(env, "terrain_levels"):
        return {}
    num_levels = getattr(getattr(env, "terrain", None), "num_rows", None)
    return terrain_level_metrics(env.terrain_levels, num_levels)


def rollout_metrics(batch: TensorDictBase) -> dict[str, float]:
    """Reward, reward terms, finished-episode return and length, expert use of a batch.

    Reads ``("next", "reward")``, every ``("next", "reward_terms", term)`` (mean per
    policy step), the episode return and length of the episodes that ended in the
    batch (torchrl's ``RewardSum`` / ``StepCounter`` entries ``("next",
    "episode_reward")`` and ``("next", "step_count")`` at ``("next", "done")``;
    absent when no episode ended) and, for MoE policies, ``("moe", "gates")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"reward": torch.ones(4, 1), "done": torch.tensor([[0], [1], [0], [1]]).bool(),
        ...     "episode_reward": torch.tensor([[1.], [2.], [3.], [4.]]), "step_count": torch.tensor([[1], [5], [2], [7]])}}, [4])
        >>> m = rollout_metrics(td); m["episode/return"], m["episode/length"], m["episode/count"]
        (3.0, 6.0, 2.0)
    """
    out: dict[str, float] = {}
    nxt = batch.get("next")
    out["rollout/reward"] = float(nxt.get("reward").float().mean())
    terms = nxt.get(layout.REWARD_TERMS_KEY, None)
    if terms is not None:
        for name in sorted(terms.keys()):
            out[f"reward_terms/{name}"] = float(terms.get(name).float().mean())
    done = nxt.get("done").reshape(-1)
    out["episode/count"] = float(done.sum())
    if done.any():
        if "episode_reward" in nxt.keys():
            out["episode/return"] = float(nxt.get("episode_reward").reshape(-1)[done].float().mean())
        if "step_count" in nxt.keys():
            out["episode/length"] = float(nxt.get("step_count").reshape(-1)[done].float().mean())
    gates = batch.get(GATES_KEY, None)
    if gates is not None:
        util = expert_utilisation(gates)
        for i, u in enumerate(util.tolist()):
            out[f"moe/expert_{i:02d}"] = u
        out["moe/min_utilisation"] = float(util.min())
    return out


def mean_metrics(items: list[Mapping[str, float | torch.Tensor]]) -> dict[str, float]:
    """Averages a list of (loss-output) dicts key by key, ignoring non-finite values.

    Tensor values are reduced where they live and read back in one transfer per
    device, so averaging a GPU update's per-minibatch losses waits for the device
    once, not once per value.

    Examples:
        >>> mean_metrics([{"a": 1.0}, {"a": 3.0, "b": float("nan")}])
        {'a': 2.0}
    """
    columns: dict[str, list[float | torch.Tensor]] = {}
    for item in items:
        for key, value in item.items():
            columns.setdefault(key, []).append(value)
    # (sum of the finite values, their count) per key, as a float64 pair on the values' device
    pairs: dict[str, torch.Tensor] = {}
    for key, values in columns.items():
        column = _column(values)
        finite = column.isfinite()
        pairs[key] = torch.stack((column.where(finite, 0.0).sum(), finite.sum().to(column.dtype)))
    by_device: dict[torch.device, list[str]] = {}
    for key, pair in pairs.items():
        by_device.setdefault(pair.device, []).append(key)
    means: dict[str, float] = {}
    for device_keys in by_device.values():
        for key, (total, count) in zip(device_keys, torch.stack([pairs[k] for k in device_keys]).tolist()):
            if count:
                means[key] = total / count
    return {key: means[key] for key in columns if key in means}


def _column(values: list[float | torch.Tensor]) -> torch.Tensor:
    """One key's values as a float64 vector: on the tensors' device when they share one, else on the CPU."""
    tensors = [v.detach().reshape(()) if isinstance(v, torch.Tensor) else None for v in values]
    devices = {t.device for t in tensors if t is not None}
    if len(devices) == 1 and all(t is not None for t in tensors):
        return torch.stack(tensors).to(torch.float64)
    return torch.tensor([float(v) for v in values], dtype=torch.float64)
