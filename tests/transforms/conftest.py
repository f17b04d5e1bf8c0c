"""A small TorchRL env with the parkour env's observation keys, for the transform tests.

The transforms are independent of the MuJoCo env; this mock writes the same
keys (nested ``("proprio", component)`` entries with the layout widths, contacts
as +-0.5 floats, optional metric depth (N, 1, 120, 160)) with values drawn from
its own seeded generator, so tests run in milliseconds.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from parkour_torchrl import layout


class ProprioDepthMockEnv(EnvBase):
    """Batched env writing ``("proprio", c)`` entries (and optionally ``"depth"``).

    ``constant=True`` writes zeros for every continuous proprio component (so a
    noise transform's output is the noise itself) and +0.5 contacts.
    """

    def __init__(
        self,
        num_envs: int = 4,
        *,
        with_depth: bool = False,
        constant: bool = False,
        episode_length: int = 1000,
        seed: int = 0,
        device: str = "cpu",
    ) -> None:
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.with_depth = with_depth
        self.constant = constant
        self.episode_length = episode_length
        self._gen = torch.Generator().manual_seed(seed)
        proprio = {}
        for name, width, _ in layout.PROPRIO_LAYOUT:
            if name == "foot_contact":
                proprio[name] = Bounded(-0.5, 0.5, shape=(num_envs, width), device=device)
            else:
                proprio[name] = Unbounded(shape=(num_envs, width), device=device)
        obs = {layout.PROPRIO_KEY: Composite(proprio, shape=(num_envs,), device=device)}
        if with_depth:
            obs[layout.DEPTH_KEY] = Unbounded(
                shape=(num_envs, 1, layout.DEPTH_HEIGHT, layout.DEPTH_WIDTH), device=device
            )
        self.observation_spec = Composite(obs, shape=(num_envs,), device=device)
        self.action_spec = Bounded(-1.0, 1.0, shape=(num_envs, layout.ACTION_DIM), device=device)
        self.reward_spec = Unbounded(shape=(num_envs, 1), device=device)
        self._steps = torch.zeros(num_envs, dtype=torch.long)

    def _observation(self) -> TensorDict:
        n = self.batch_size[0]
        proprio = {}
        for name, width, _ in layout.PROPRIO_LAYOUT:
            if name == "foot_contact":
                contact = torch.rand(n, width, generator=self._gen) < (0.0 if self.constant else 0.5)
                proprio[name] = torch.where(contact, -0.5, 0.5) if not self.constant else torch.full((n, width), 0.5)
            elif self.constant:
                proprio[name] = torch.zeros(n, width)
            else:
                proprio[name] = torch.randn(n, width, generator=self._gen)
        out = {layout.PROPRIO_KEY: TensorDict(proprio, batch_size=[n])}
        if self.with_depth:
            # Metric depth with a floor ramp and a box: edges for the contour step,
            # values beyond both clip bounds.
            rows = torch.linspace(4.0, 0.05, layout.DEPTH_HEIGHT)[:, None]
            depth = rows.expand(layout.DEPTH_HEIGHT, layout.DEPTH_WIDTH).clone()
            depth[40:80, 60:100] = 0.8
            depth = depth + 0.05 * torch.rand(n, 1, layout.DEPTH_HEIGHT, layout.DEPTH_WIDTH, generator=self._gen)
            out[layout.DEPTH_KEY] = depth
        return TensorDict(out, batch_size=[n]).to(self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        self._steps.zero_()
        td = self._observation()
        td.set("done", torch.zeros(n, 1, dtype=torch.bool, device=self.device))
        td.set("terminated", torch.zeros(n, 1, dtype=torch.bool, device=self.device))
        return td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = self.batch_size[0]
        self._steps += 1
        td = self._observation()
        done = (self._steps >= self.episode_length).unsqueeze(-1).to(self.device)
        td.set("reward", torch.zeros(n, 1, device=self.device))
        td.set("done", done)
        td.set("terminated", done.clone())
        return td

    def _set_seed(self, seed: int | None) -> None:
        self._gen.manual_seed(0 if seed is None else seed)


@pytest.fixture
def mock_env_cls():
    return ProprioDepthMockEnv
