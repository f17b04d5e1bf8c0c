"""What the teacher sees (parkour_torchrl/modules/teacher_inputs.py): the noisy proprio, its history, the specs."""

import pytest
import torch
from torchrl.envs import TransformedEnv

from parkour_torchrl import layout
from parkour_torchrl.modules.teacher_inputs import ACTOR_PROPRIO_KEY, PROPRIO_HISTORY_KEY, teacher_env_transforms
from tests.objectives.parkour_env_double import ParkourEnvDouble


def test_env_transforms_make_a_noisy_proprio_and_its_history():
    torch.manual_seed(0)
    env = TransformedEnv(ParkourEnvDouble(4, episode_length=50), teacher_env_transforms(noise=True))
    td = env.rollout(12, break_when_any_done=False)
    proprio = td[ACTOR_PROPRIO_KEY]
    clean = td["critic", "proprio"]
    assert proprio.shape == (4, 12, 48)
    assert not torch.allclose(proprio, clean)  # noise on the actor's copy only
    hist = td[PROPRIO_HISTORY_KEY].reshape(4, 12, layout.HISTORY_LEN, 48)
    # o_{t-10} ... o_{t-1}: the newest entry is the previous frame, never the current one.
    assert torch.equal(hist[:, 1:, -1], proprio[:, :-1])
    assert torch.equal(hist[:, 11], proprio[:, 1:11])
    assert torch.equal(hist[:, 0], proprio[:, :1].expand(4, layout.HISTORY_LEN, 48))  # padded with the reset frame
    assert torch.equal(hist[:, 3, :7], proprio[:, :1].expand(4, 7, 48))
    assert ("actor", "proprio_frames") not in td.keys(True)
    # the contact components after the flips are still +-0.5
    fc = proprio[..., layout.proprio_slice("foot_contact")]
    assert set(fc.unique().tolist()) <= {-0.5, 0.5}
    noiseless = TransformedEnv(ParkourEnvDouble(4), teacher_env_transforms(noise=False)).rollout(3)
    assert torch.equal(noiseless[ACTOR_PROPRIO_KEY], noiseless["critic", "proprio"])


def test_env_transforms_reject_bad_history():
    with pytest.raises(ValueError, match="history_len"):
        teacher_env_transforms(history_len=0)


def test_teacher_transforms_on_the_real_env_pass_torchrl_spec_checks():
    from torchrl.envs.utils import check_env_specs

    from parkour_torchrl.envs import ParkourEnv

    env = TransformedEnv(
        ParkourEnv(num_envs=2, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0),
        teacher_env_transforms(noise=True),
    )
    check_env_specs(env, seed=None)
    td = env.rollout(2)
    assert td["next", PROPRIO_HISTORY_KEY].shape == (2, 2, 480)


def test_history_restarts_at_every_episode_start():
    torch.manual_seed(0)
    env = TransformedEnv(ParkourEnvDouble(3, episode_length=5), teacher_env_transforms(noise=False))
    td = env.rollout(9, break_when_any_done=False)
    proprio, hist = td[ACTOR_PROPRIO_KEY], td[PROPRIO_HISTORY_KEY].reshape(3, 9, layout.HISTORY_LEN, 48)
    # Steps 0 and 5 start an episode: their history is the reset frame alone, the one before it never leaks in.
    for start in (0, 5):
        assert torch.equal(hist[:, start], proprio[:, start : start + 1].expand(3, layout.HISTORY_LEN, 48))
    assert torch.equal(hist[:, 7, -2:], proprio[:, 5:7])
