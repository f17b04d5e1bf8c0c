"""disable_noise, stochastic_transforms, set_noise_seed across env and transform stacks."""

from __future__ import annotations

import functools
import pickle

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, ParallelEnv, SerialEnv, StepCounter, TransformedEnv

from parkour_torchrl.transforms import (
    FootContactFlip,
    ObservationNoise,
    StochasticTransform,
    disable_noise,
    make_depth_pipeline,
    set_noise_seed,
    stochastic_transforms,
)


def test_finds_transforms_in_nested_envs_and_composes(mock_env_cls):
    noise, flip = ObservationNoise.paper(), FootContactFlip()
    depth = make_depth_pipeline("train")
    inner = TransformedEnv(mock_env_cls(with_depth=True), Compose(noise, Compose(StepCounter(), depth)))
    outer = TransformedEnv(inner, flip, auto_unwrap=False)
    assert outer.base_env is inner
    found = stochastic_transforms(outer)
    assert found[0] is noise and found[-1] is flip
    names = [type(t).__name__ for t in found]
    assert names == [
        "ObservationNoise",
        "DepthContourArtifacts",
        "DepthRectangleArtifacts",
        "DepthGaussianBlur",
        "FootContactFlip",
    ]
    assert all(isinstance(t, StochasticTransform) for t in found)


def test_disable_noise_restores_previous_state_even_on_error():
    noise, flip = ObservationNoise(in_keys=["a"], std=1.0), FootContactFlip(in_keys=["c"])
    flip.enable_noise(False)  # already off before: must stay off after
    stack = Compose(noise, flip)
    with pytest.raises(RuntimeError, match="boom"):
        with disable_noise(stack) as switched:
            assert switched == [noise, flip]
            assert not noise.noise_enabled and not flip.noise_enabled
            raise RuntimeError("boom")
    assert noise.noise_enabled and not flip.noise_enabled


def test_disable_noise_on_a_single_transform_and_module():
    noise = ObservationNoise(in_keys=["a"], std=1.0)
    holder = torch.nn.ModuleList([noise])
    with disable_noise(holder):
        out = noise(TensorDict(a=torch.ones(5)))["a"]
    assert torch.equal(out, torch.ones(5))
    assert noise(TensorDict(a=torch.ones(5)))["a"].ne(1).any()


def test_disable_noise_reaches_serial_env_workers(mock_env_cls):
    env = SerialEnv(2, lambda: TransformedEnv(mock_env_cls(), ObservationNoise.paper()))
    env.start()
    try:
        assert len(stochastic_transforms(env)) == 2
    finally:
        env.close()


def _noisy_mock_env():  # module level: spawned workers import it
    from tests.transforms.conftest import ProprioDepthMockEnv

    return TransformedEnv(ProprioDepthMockEnv(), Compose(StepCounter(), FootContactFlip()))


def test_transforms_around_a_parallel_env_are_found_and_workers_noise_is_refused(mock_env_cls):
    clean = ParallelEnv(1, functools.partial(mock_env_cls), mp_start_method="spawn")
    around = TransformedEnv(clean, ObservationNoise.paper())
    assert stochastic_transforms(clean) == []
    assert [type(t).__name__ for t in stochastic_transforms(around)] == ["ObservationNoise"]
    with disable_noise(around) as switched:
        assert not switched[0].noise_enabled
    noisy_workers = TransformedEnv(ParallelEnv(1, _noisy_mock_env, mp_start_method="spawn"), ObservationNoise.paper())
    with pytest.raises(ValueError, match=r"workers hold stochastic transforms \(FootContactFlip\)"):
        set_noise_seed(noisy_workers, 0)


def test_bad_argument_is_refused():
    with pytest.raises(ValueError, match="expected a TorchRL env"):
        stochastic_transforms(42)


def test_set_noise_seed_makes_env_rollouts_repeat(mock_env_cls):
    def rollout(seed):
        env = TransformedEnv(
            mock_env_cls(num_envs=2, with_depth=True), Compose(ObservationNoise.paper(), FootContactFlip(),
                                                               make_depth_pipeline("train"))
        )
        env.set_seed(seed)
        set_noise_seed(env, seed)
        torch.manual_seed(seed)  # the random policy
        return env.rollout(4)

    a, b, c = rollout(7), rollout(7), rollout(8)
    assert (a == b).all()
    assert not torch.equal(a["next", "proprio", "joint_vel"], c["next", "proprio", "joint_vel"])


def test_set_noise_seed_gives_each_transform_its_own_stream():
    first, second = ObservationNoise(in_keys=["a"], std=1.0), ObservationNoise(in_keys=["a"], std=1.0)
    set_noise_seed(Compose(first, second), 0)
    assert not torch.equal(first(TensorDict(a=torch.zeros(8)))["a"], second(TensorDict(a=torch.zeros(8)))["a"])


def test_unseeded_transforms_follow_torch_manual_seed():
    torch.manual_seed(3)
    a = ObservationNoise(in_keys=["a"], std=1.0)(TensorDict(a=torch.zeros(8)))["a"]
    torch.manual_seed(3)
    b = ObservationNoise(in_keys=["a"], std=1.0)(TensorDict(a=torch.zeros(8)))["a"]
    assert torch.equal(a, b)


@pytest.mark.parametrize("seed", [-1, 1.5, "0", True])
def test_set_seed_rejects_non_integers(seed):
    with pytest.raises(ValueError, match="seed"):
        FootContactFlip().set_seed(seed)


def test_pickled_transform_continues_the_same_stream():
    noise = ObservationNoise(in_keys=["a"], std=1.0, seed=0)
    noise(TensorDict(a=torch.zeros(3)))
    restored = pickle.loads(pickle.dumps(noise))
    assert torch.equal(noise(TensorDict(a=torch.zeros(3)))["a"], restored(TensorDict(a=torch.zeros(3)))["a"])


def test_env_state_dict_saves_and_resumes_the_noise_streams(mock_env_cls):
    env = TransformedEnv(mock_env_cls(num_envs=2, with_depth=True),
                         Compose(ObservationNoise.paper(), FootContactFlip(), make_depth_pipeline("train")))
    set_noise_seed(env, 5)
    env.reset()
    td = env.base_env.reset()  # raw observations, for the transforms to apply again and again
    saved = env.state_dict()
    assert any(k.endswith("_extra_state") for k in saved)
    first = [env.transform(td.clone()) for _ in range(3)]
    for t in stochastic_transforms(env):  # a different stream: the load must bring the saved one back
        t.set_seed(123)
    env.load_state_dict(saved)
    again = [env.transform(td.clone()) for _ in range(3)]
    for a, b in zip(first, again):
        assert (a == b).all()
    fresh = ObservationNoise.paper()
    with pytest.raises(ValueError, match="extra state"):
        fresh.set_extra_state({"seed": 0})
