"""The teacher's observation stack on the real ParkourEnv (slow: builds a MuJoCo scene)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import CatFrames, CatTensors, Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from parkour_torchrl import layout
from parkour_torchrl.transforms import FootContactFlip, ObservationNoise, disable_noise


@pytest.mark.slow
def test_noise_stack_on_parkour_env_against_the_critic_proprio():
    from parkour_torchrl.envs import ParkourEnv

    base = ParkourEnv(num_envs=16, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0)
    components = [(layout.PROPRIO_KEY, name) for name in layout.PROPRIO_KEYS]
    noise = ObservationNoise.paper(seed=0)
    env = TransformedEnv(
        base,
        Compose(
            noise,
            FootContactFlip(seed=1),
            CatTensors(in_keys=components, out_key="proprio_vec", del_keys=False, sort=False),
            CatFrames(N=layout.HISTORY_LEN, dim=-1, in_keys=["proprio_vec"], out_keys=["proprio_history"]),
        ),
    )
    check_env_specs(env)
    td = env.rollout(10, break_when_any_done=False)
    diff = td["proprio_vec"] - td[layout.CRITIC_PROPRIO_KEY]
    for key, std in noise.stds.items():
        assert diff[..., layout.proprio_slice(key[1])].std().item() == pytest.approx(float(std), rel=0.15)
    for name in ("command", "last_action"):
        assert diff[..., layout.proprio_slice(name)].abs().max() == 0
    with disable_noise(env):
        td = env.rollout(3, break_when_any_done=False)
    assert torch.equal(td["proprio_vec"], td[layout.CRITIC_PROPRIO_KEY])
