"""A small EnvBase test double with exactly the keys and specs of ``ParkourEnv``.

The PPO teacher is built and tested against this double so that the objectives do
not depend on the MuJoCo simulation. It is a legitimate fixture: a linear
point-mass toy whose observations have the real env's layout (nested proprio
components, heading, scandots, privileged physics and robot vectors, the
noise-free critic proprio and the per-term rewards), a learnable reward
(tracking a per-env target action), a fixed episode length and a toy curriculum
(``terrain_levels`` moves up when the return of an episode is high).

The reset state is a deterministic function of the env index so that a run
resumed at an iteration boundary (when every episode has just ended) sees the
same data as an uninterrupted one; the transition noise is drawn from torch's
global generator, which checkpoints record.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from parkour_torchrl import layout

REWARD_TERMS = ("tracking_goal_vel", "action_rate")


class ParkourEnvDouble(EnvBase):
    """Batched toy env with the observation keys of the real ``ParkourEnv``."""

    def __init__(
        self,
        num_envs: int = 4,
        device: str | torch.device = "cpu",
        seed: int = 0,
        episode_length: int = 8,
        num_levels: int = 10,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.episode_length = episode_length
        self.num_levels = num_levels
        gen = torch.Generator().manual_seed(1234)
        # Per-env fixed "physics" so that priv_phys is informative.
        self._priv_phys = torch.rand(num_envs, layout.PRIV_PHYS_DIM, generator=gen).to(self.device)
        self._target = torch.randn(layout.ACTION_DIM, layout.PROPRIO_DIM, generator=gen).to(self.device) * 0.1
        self.terrain_levels = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._state = torch.zeros(num_envs, layout.PROPRIO_DIM, device=self.device)
        self._t = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._episode_return = torch.zeros(num_envs, device=self.device)
        self._make_specs()

    def _make_specs(self) -> None:
        b = self.batch_size
        proprio = Composite(
            {k: Unbounded(shape=(*b, layout.PROPRIO_DIMS[k])) for k in layout.PROPRIO_KEYS}, shape=b
        )
        self.observation_spec = Composite(
            {
                layout.PROPRIO_KEY: proprio,
                layout.HEADING_KEY: Unbounded(shape=(*b, layout.HEADING_DIM)),
                layout.SCANDOTS_KEY: Unbounded(shape=(*b, layout.SCANDOTS_DIM)),
                layout.PRIV_PHYS_KEY: Unbounded(shape=(*b, layout.PRIV_PHYS_DIM)),
                layout.PRIV_ROBOT_KEY: Unbounded(shape=(*b, layout.PRIV_ROBOT_DIM)),
                "critic": Composite({"proprio": Unbounded(shape=(*b, layout.PROPRIO_DIM))}, shape=b),
                layout.REWARD_TERMS_KEY: Composite(
                    {t: Unbounded(shape=(*b, 1)) for t in REWARD_TERMS}, shape=b
                ),
            },
            shape=b,
        )
        self.action_spec = Unbounded(shape=(*b, layout.ACTION_DIM))
        self.reward_spec = Unbounded(shape=(*b, 1))
        self.done_spec = Composite(
            {k: Categorical(2, shape=(*b, 1), dtype=torch.bool) for k in ("done", "terminated", "truncated")},
            shape=b,
        )

    def _observation(self) -> TensorDictBase:
        s = self._state
        proprio = {}
        for key in layout.PROPRIO_KEYS:
            proprio[key] = s[..., layout.proprio_slice(key)].clone()
        proprio["foot_contact"] = torch.where(proprio["foot_contact"] > 0, 0.5, -0.5)
        critic = torch.cat([proprio[k] for k in layout.PROPRIO_KEYS], -1)
        scan = s[..., :1].expand(-1, layout.SCANDOTS_DIM).clone()
        robot = torch.zeros(self.num_envs, layout.PRIV_ROBOT_DIM, device=self.device)
        robot[:, :3] = s[:, :3]
        return TensorDict(
            {
                layout.PROPRIO_KEY: TensorDict(proprio, batch_size=self.batch_size),
                layout.HEADING_KEY: s[..., 3:5].clone(),
                layout.SCANDOTS_KEY: scan,
                layout.PRIV_PHYS_KEY: self._priv_phys.clone(),
                layout.PRIV_ROBOT_KEY: robot,
                "critic": TensorDict({"proprio": critic}, batch_size=self.batch_size),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _initial_state(self, env_ids: torch.Tensor) -> torch.Tensor:
        # Deterministic in the env index (see the module docstring).
        base = torch.linspace(-1.0, 1.0, layout.PROPRIO_DIM, device=self.device)
        return base * (1 + env_ids.float().unsqueeze(-1)) / self.num_envs

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs)
        else:
            mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        ids = mask.nonzero().squeeze(-1)
        # Toy curriculum: promote the envs whose finished episode went well.
        finished = mask & (self._t >= self.episode_length)
        promote = finished & (self._episode_return > 0.5 * self.episode_length)
        demote = finished & (self._episode_return < 0.1 * self.episode_length)
        self.terrain_levels = (self.terrain_levels + promote.long() - demote.long()).clamp(0, self.num_levels - 1)
        self._state[ids] = self._initial_state(ids)
        self._t[ids] = 0
        self._episode_return[ids] = 0
        out = self._observation()
        out.set("reward_terms", self._reward_terms(torch.zeros(self.num_envs, layout.ACTION_DIM, device=self.device)) * 0)
        done = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        out.set("done", done)
        out.set("terminated", done.clone())
        out.set("truncated", done.clone())
        return out

    def _reward_terms(self, action: torch.Tensor) -> TensorDictBase:
        target = self._state @ self._target.T
        err = (action - target).pow(2).mean(-1, keepdim=True)
        return TensorDict(
            {
                "tracking_goal_vel": torch.exp(-err),
                "action_rate": -0.01 * action.pow(2).mean(-1, keepdim=True),
            },
            batch_size=self.batch_size,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        terms = self._reward_terms(action)
        reward = sum(terms.get(t) for t in REWARD_TERMS)
        self._episode_return += reward.squeeze(-1)
        self._state = 0.9 * self._state + 0.1 * torch.randn_like(self._state)
        self._state[:, :12] += 0.05 * action.clamp(-5, 5)
        self._t += 1
        truncated = (self._t >= self.episode_length).unsqueeze(-1)
        terminated = torch.zeros_like(truncated)
        out = self._observation()
        out.set("reward_terms", terms)
        out.set("reward", reward)
        out.set("done", truncated | terminated)
        out.set("terminated", terminated)
        out.set("truncated", truncated)
        return out

    def _set_seed(self, seed: int | None) -> None:
        return None

    def curriculum_state_dict(self) -> dict:
        return {"terrain_levels": self.terrain_levels.clone()}

    def load_curriculum_state_dict(self, state: dict) -> None:
        self.terrain_levels = state["terrain_levels"].to(self.device).clone()
