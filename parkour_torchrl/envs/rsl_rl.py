"""Train a TorchRL env (``ParkourEnv``, with any transforms) with rsl_rl's ``OnPolicyRunner``.

rsl_rl (``pip install -e .[rsl_rl]``; tested with rsl-rl-lib 6.1.0) drives a
``rsl_rl.env.VecEnv``: ``get_observations()`` and ``step(actions)`` over batched tensors,
with the observations as a TensorDict of named groups. :class:`RslRlVecEnv` is that
interface over a batched TorchRL env: each group is the concatenation of chosen entries
of the env's observation (a nested entry such as ``"proprio"`` contributes all of its
leaves, in spec order), the step resets the finished environments itself
(``step_and_maybe_reset``, so the returned observations are those of the new episodes,
as rsl_rl expects), and ``extras["time_outs"]`` is TorchRL's ``truncated`` (rsl_rl
bootstraps the value there).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase

from parkour_torchrl import layout

try:
    from rsl_rl.env import VecEnv as _VecEnv
except ImportError:  # rsl_rl is optional: the adapter still imports, and says what to install when built
    _VecEnv = object

__all__ = ["DEFAULT_OBS_GROUPS", "RslRlVecEnv"]

# The teacher's inputs (proprio, scandots, privileged physics and robot state; the
# critic's noise-free proprio), as rsl_rl's "policy" and "critic" groups.
DEFAULT_OBS_GROUPS: dict[str, tuple[NestedKey, ...]] = {
    "policy": (layout.PROPRIO_KEY, layout.SCANDOTS_KEY, layout.PRIV_PHYS_KEY, layout.PRIV_ROBOT_KEY),
    "critic": (layout.CRITIC_PROPRIO_KEY, layout.SCANDOTS_KEY, layout.PRIV_PHYS_KEY, layout.PRIV_ROBOT_KEY),
}


class RslRlVecEnv(_VecEnv):
    """rsl_rl's ``VecEnv`` over a batched TorchRL env.

    Args:
        env: a TorchRL env with batch size ``(num_envs,)``: a ``ParkourEnv`` or a
            ``TransformedEnv`` around one (observation noise, ...).
        obs_groups: rsl_rl group name -> the env entries concatenated into it (default
            :data:`DEFAULT_OBS_GROUPS`). Map them to the actor and critic with the
            runner config's ``obs_groups`` (``{"actor": ["policy"], "critic": ["critic"]}``).
        max_episode_length: the episode length in steps (default: the env's
            ``max_episode_steps``); rsl_rl reads it for ``init_at_random_ep_len``, which
            only changes :attr:`episode_length_buf` here: a ``ParkourEnv`` starts its
            episodes at random steps through its own ``random_initial_episode_length``.
        log_keys: entries of the step's ``"next"`` tensordict whose mean is logged each
            step under ``extras["log"]["/<key>"]`` (default: the reward terms, when present).
        cfg: what rsl_rl's logger stores as the env config.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> env = RslRlVecEnv(ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 1, "types": ["flat"],
        ...                                          "weights": [1.0]}, num_threads=1, seed=0))
        >>> obs = env.get_observations()
        >>> obs["policy"].shape, obs["critic"].shape
        (torch.Size([2, 218]), torch.Size([2, 218]))
        >>> obs, rewards, dones, extras = env.step(torch.zeros(2, env.num_actions))
        >>> rewards.shape, dones.shape, extras["time_outs"].shape
        (torch.Size([2]), torch.Size([2]), torch.Size([2]))
    """

    def __init__(
        self,
        env: EnvBase,
        obs_groups: Mapping[str, Sequence[NestedKey]] | None = None,
        *,
        max_episode_length: int | None = None,
        log_keys: Sequence[NestedKey] | None = None,
        cfg: dict | object | None = None,
    ) -> None:
        if _VecEnv is object:
            raise ImportError("RslRlVecEnv needs rsl_rl: pip install -e .[rsl_rl] (rsl-rl-lib)")
        if len(env.batch_size) != 1:
            raise ValueError(f"RslRlVecEnv needs an env with batch size (num_envs,), got {tuple(env.batch_size)}")
        self.env = env
        self.num_envs = int(env.batch_size[0])
        self.num_actions = int(env.action_spec.shape[-1])
        self.device = env.device if env.device is not None else torch.device("cpu")
        self.obs_groups = {name: list(keys) for name, keys in (obs_groups or DEFAULT_OBS_GROUPS).items()}
        if not self.obs_groups or any(not keys for keys in self.obs_groups.values()):
            raise ValueError(f"obs_groups must map each group name to at least one entry, got {self.obs_groups}")
        observation_keys = set(env.observation_spec.keys(True, True))
        for name, keys in self.obs_groups.items():
            for key in keys:
                if key not in env.observation_spec.keys(True):
                    raise ValueError(f"obs group {name!r}: the env has no observation {key!r}; "
                                     f"its observations are {sorted(map(str, observation_keys))}")
        if max_episode_length is None:
            max_episode_length = getattr(env, "max_episode_steps", None)
            if max_episode_length is None:
                raise ValueError("the env has no max_episode_steps: pass max_episode_length")
        self.max_episode_length = int(max_episode_length)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        if log_keys is None:
            terms = env.observation_spec.get(layout.REWARD_TERMS_KEY, None)
            log_keys = [(layout.REWARD_TERMS_KEY, name) for name in terms.keys()] if terms is not None else []
        self.log_keys = list(log_keys)
        self.cfg = {} if cfg is None else cfg
        self._td: TensorDictBase = env.reset()

    def _group(self, td: TensorDictBase, keys: Sequence[NestedKey]) -> torch.Tensor:
        pieces = []
        for key in keys:
            value = td.get(key)
            if isinstance(value, TensorDictBase):
                pieces.extend(leaf.reshape(self.num_envs, -1) for leaf in value.values(True, True))
            else:
                pieces.append(value.reshape(self.num_envs, -1))
        return torch.cat([p.float() for p in pieces], dim=-1)

    def _observations(self, td: TensorDictBase) -> TensorDict:
        return TensorDict({name: self._group(td, keys) for name, keys in self.obs_groups.items()},
                          batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        """The current observations, one tensor per group."""
        return self._observations(self._td)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Steps every env with ``actions`` ``(num_envs, num_actions)``, resetting those whose episode ended."""
        if actions.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must have shape {(self.num_envs, self.num_actions)}, got {tuple(actions.shape)}")
        td = self._td.set("action", actions.to(self.device))
        stepped, self._td = self.env.step_and_maybe_reset(td)
        nxt = stepped.get("next")
        rewards = nxt.get("reward").reshape(self.num_envs).float()
        dones = nxt.get("done").reshape(self.num_envs)
        truncated = nxt.get("truncated", None)
        time_outs = (truncated if truncated is not None else torch.zeros_like(dones)).reshape(self.num_envs)
        self.episode_length_buf += 1
        self.episode_length_buf[dones] = 0
        log = {f"/{'/'.join(k) if isinstance(k, tuple) else k}": nxt.get(k).float().mean() for k in self.log_keys}
        extras = {"time_outs": time_outs, "log": log}
        return self._observations(self._td), rewards, dones.long(), extras
