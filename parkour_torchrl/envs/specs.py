"""The TorchRL specs of a :class:`~parkour_torchrl.envs.parkour_env.ParkourEnv` (observations, action, reward, dones) and the check of a step's action."""

from __future__ import annotations

from typing import Sequence

import torch
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded

from parkour_torchrl import layout
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2

#: The done entries of every step, in the order the env writes them.
DONE_KEYS: tuple[str, ...] = ("done", "terminated", "truncated")


def env_specs(batch_size: torch.Size, device: torch.device | None, reward_names: Sequence[str],
              depth_shape: tuple[int, ...] | None = None, depth_far: float = 0.0) -> dict[str, TensorSpec]:
    """``observation_spec``, ``action_spec``, ``reward_spec`` and ``done_spec`` of ``batch_size`` envs.

    Args:
        batch_size: ``[num_envs]``.
        device: the env's device.
        reward_names: the reward terms, one ``("reward_terms", name)`` entry each.
        depth_shape: the depth image's shape, with a depth camera (None: no ``"depth"``).
        depth_far: the camera's far plane (m), the depth's upper bound.

    Examples:
        >>> specs = env_specs(torch.Size([4]), None, ["collision"])
        >>> specs["observation_spec"]["reward_terms", "collision"].shape, specs["action_spec"].shape
        (torch.Size([4, 1]), torch.Size([4, 12]))
    """
    n, f32 = batch_size, torch.float32

    def vec(width: int) -> Unbounded:
        return Unbounded(shape=(*n, width), dtype=f32, device=device)

    proprio = Composite({c: vec(w) for c, w in layout.PROPRIO_DIMS.items()}, shape=n, device=device)
    observation = Composite(
        {
            layout.PROPRIO_KEY: proprio,
            layout.HEADING_KEY: vec(layout.HEADING_DIM),
            layout.SCANDOTS_KEY: Bounded(-1.0, 1.0, shape=(*n, layout.SCANDOTS_DIM), dtype=f32, device=device),
            layout.PRIV_PHYS_KEY: vec(layout.PRIV_PHYS_DIM),
            layout.PRIV_ROBOT_KEY: vec(layout.PRIV_ROBOT_DIM),
            "critic": Composite({"proprio": vec(layout.PROPRIO_DIM)}, shape=n, device=device),
            layout.REWARD_TERMS_KEY: Composite({t: vec(1) for t in reward_names}, shape=n, device=device),
            "episode_distance": vec(1),
        },
        shape=n,
        device=device,
    )
    if depth_shape is not None:
        observation[layout.DEPTH_KEY] = Bounded(0.0, depth_far, shape=(*n, *depth_shape), dtype=f32, device=device)
    return {
        "observation_spec": observation,
        "action_spec": Bounded(-go2.ACTION_CLIP, go2.ACTION_CLIP, shape=(*n, go2.NUM_JOINTS), dtype=f32, device=device),
        "reward_spec": Unbounded(shape=(*n, 1), dtype=f32, device=device),
        "done_spec": Composite({k: Bounded(0, 1, shape=(*n, 1), dtype=torch.bool, device=device) for k in DONE_KEYS},
                               shape=n, device=device),
    }


def checked_action(spec: TensorSpec, action: torch.Tensor | None,
                   device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """``(action, bad)``: a step's action on ``device``, clipped to +-ACTION_CLIP, and (n,) bool, its non-finite rows.

    A non-finite action never reaches MuJoCo (it would zero the controls of that
    simulation mid-step): its row is zeroed here and the env terminates it as if it diverged.

    Raises:
        ConfigError: for a missing action, or one of another shape or dtype than ``spec``.

    Examples:
        >>> spec = env_specs(torch.Size([2]), None, [])["action_spec"]
        >>> action, bad = checked_action(spec, torch.tensor([[9.0] * 12, [float("nan")] * 12]), torch.device("cpu"))
        >>> action[:, 0].tolist(), bad.tolist()
        ([4.800000190734863, 0.0], [False, True])
    """
    if action is None:
        raise ConfigError(f"ParkourEnv.step needs an 'action' entry (shape {tuple(spec.shape)}, dtype {spec.dtype}); "
                          "the tensordict has none")
    if action.shape != spec.shape or action.dtype != spec.dtype:
        raise ConfigError(f"action must match the action spec: shape {tuple(spec.shape)}, dtype {spec.dtype}; "
                          f"got shape {tuple(action.shape)}, dtype {action.dtype}")
    action = action.to(device)
    bad = ~torch.isfinite(action).all(dim=-1)
    if device.type != "cpu" or bad.any():  # no host sync per step on a GPU
        action = torch.where(bad[:, None], torch.zeros_like(action), action)
    return action.clamp(-go2.ACTION_CLIP, go2.ACTION_CLIP), bad
