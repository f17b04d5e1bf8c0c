"""ParkourEnv inside TorchRL's ParallelEnv: seeds, noise transforms around it, checkpoints."""

from __future__ import annotations

import signal

import pytest
import torch
from torchrl.envs import ParallelEnv, TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.transforms import ObservationNoise, disable_noise, set_noise_seed, stochastic_transforms
from parkour_torchrl.utils import make_training_checkpoint, restore_random_state, restore_training_checkpoint

SMALL_GRID = {"num_rows": 2, "num_cols": 6}


def make_unseeded_env() -> ParkourEnv:  # module level: the spawned workers import it
    return ParkourEnv(num_envs=4, terrain=SMALL_GRID, num_threads=1)


@pytest.fixture(scope="module")
def parallel_env():
    env = TransformedEnv(ParallelEnv(2, make_unseeded_env, mp_start_method="spawn"),
                         ObservationNoise.paper(out_prefix="noisy", seed=0))
    env.rollout(2)
    yield env
    env.close()


@pytest.fixture
def deadline():
    """Fails a test that hangs (the checkpoint used to loop forever on a ParallelEnv) instead of blocking CI."""

    def on_alarm(signum, frame):
        raise TimeoutError("timed out after 120 s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


class _Net(torch.nn.Linear):
    def __init__(self):
        super().__init__(1, 1)
        self.config = {"actor_name": "linear", "actor_kwargs": {}}


def test_unseeded_workers_differ(parallel_env):
    td = parallel_env.reset()
    # (workers, envs, 29): the randomised friction, masses and gains of each env.
    phys = td["priv_phys"]
    assert not torch.equal(phys[0], phys[1])
    seeds = parallel_env.base_env.initial_seed
    assert len(set(seeds)) == 2


def test_noise_transforms_around_a_parallel_env_are_reached(parallel_env):
    (noise,) = stochastic_transforms(parallel_env)
    assert isinstance(noise, ObservationNoise)
    with disable_noise(parallel_env):
        td = parallel_env.reset()
        assert torch.equal(td["noisy", "joint_pos"], td["proprio", "joint_pos"])
    assert set_noise_seed(parallel_env, 1) == [noise]


def test_checkpoint_holds_and_restores_each_workers_curriculum(parallel_env, deadline):
    ckpt = make_training_checkpoint(iteration=0, model=_Net(), optimizers={}, env=parallel_env)
    workers = ckpt["curriculum"]["workers"]
    assert len(workers) == 2 and all(w["rows"].shape == (4,) for w in workers)
    assert len(ckpt["noise_generators"]) == 1

    moved = [dict(w, rows=torch.full((4,), 1), cols=torch.arange(4) + i) for i, w in enumerate(workers)]
    restore_training_checkpoint(dict(ckpt, curriculum={"workers": moved}), model=_Net(), optimizers={},
                                env=parallel_env)
    restore_random_state(ckpt, parallel_env)
    levels = parallel_env.base_env.terrain_levels
    cols = parallel_env.base_env.terrain_cols
    assert [lv.tolist() for lv in levels] == [[1] * 4, [1] * 4]
    assert [c.tolist() for c in cols] == [[0, 1, 2, 3], [1, 2, 3, 4]]


def test_checkpoint_round_trip_through_a_serial_env():
    from torchrl.envs import SerialEnv

    env = SerialEnv(2, make_unseeded_env)
    env.reset()
    ckpt = make_training_checkpoint(iteration=0, model=_Net(), optimizers={}, env=env)
    moved = [dict(w, rows=torch.full((4,), i)) for i, w in enumerate(ckpt["curriculum"]["workers"])]
    restore_training_checkpoint(dict(ckpt, curriculum={"workers": moved}), model=_Net(), optimizers={}, env=env)
    assert [lv.tolist() for lv in env.terrain_levels] == [[0] * 4, [1] * 4]
    with pytest.raises(ValueError, match="holds the curricula of 2 workers but the env is a single ParkourEnv"):
        restore_training_checkpoint(ckpt, model=_Net(), optimizers={}, env=make_unseeded_env())
    env.close()
