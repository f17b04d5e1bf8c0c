"""ObservationNoise and FootContactFlip: statistics, keys, specs, env and collector use."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import CatFrames, CatTensors, Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from parkour_torchrl import layout
from parkour_torchrl.transforms import FootContactFlip, ObservationNoise, disable_noise

NOISY = [("proprio", name) for name in ("ang_vel", "rotation", "joint_pos", "joint_vel")]


def _zeros(n: int) -> TensorDict:
    proprio = {name: torch.zeros(n, width) for name, width, _ in layout.PROPRIO_LAYOUT}
    proprio["foot_contact"] = torch.full((n, 4), 0.5)
    return TensorDict({"proprio": TensorDict(proprio, batch_size=[n])}, batch_size=[n])


def test_paper_preset_is_table_ii_times_observation_scale():
    noise = ObservationNoise.paper()
    stds = {key[1]: float(value) for key, value in noise.stds.items()}
    assert set(noise.in_keys) == set(NOISY)
    assert stds["ang_vel"] == pytest.approx(0.2 * 0.25)
    assert stds["rotation"] == pytest.approx(0.025)
    assert stds["joint_pos"] == pytest.approx(0.01)
    assert stds["joint_vel"] == pytest.approx(1.5 * 0.05)
    for name in stds:
        assert stds[name] == pytest.approx(layout.PAPER_NOISE_STD[name] * layout.PROPRIO_SCALES[name])


def test_noise_sample_std_within_3_percent_of_setting():
    noise = ObservationNoise.paper(seed=0)
    td = noise(_zeros(20000))
    for key, std in noise.stds.items():
        sample = td[key]
        assert abs(sample.mean().item()) < 0.05 * float(std)  # ~7 standard errors
        assert sample.std().item() == pytest.approx(float(std), rel=0.03)
    # Components without noise are untouched.
    assert torch.equal(td["proprio", "command"], torch.zeros(20000, 3))
    assert torch.equal(td["proprio", "last_action"], torch.zeros(20000, 12))


def test_noise_over_many_env_steps_matches_std(mock_env_cls):
    env = TransformedEnv(mock_env_cls(num_envs=64, constant=True), ObservationNoise.paper(seed=1))
    rollout = env.rollout(200)
    for key, std in env.transform.stds.items():
        assert rollout["next", *key].std().item() == pytest.approx(float(std), rel=0.03)
        # The reset observation is noised too.
        assert rollout[key][:, 0].abs().sum() > 0


def test_out_keys_keep_the_clean_values():
    noise = ObservationNoise.paper(out_prefix="noisy_proprio", seed=0)
    td = noise(_zeros(100))
    for key in NOISY:
        assert torch.equal(td[key], torch.zeros_like(td[key]))
        assert td["noisy_proprio", key[1]].std() > 0


def test_per_element_std_tensor():
    std = torch.tensor([0.0, 1.0, 10.0])
    td = ObservationNoise(in_keys=["obs"], std=std, seed=0)(TensorDict(obs=torch.zeros(50000, 3), batch_size=[50000]))
    measured = td["obs"].std(0)
    assert measured[0] == 0
    assert measured[1:].tolist() == pytest.approx([1.0, 10.0], rel=0.03)


def test_std_mapping_and_sequence_forms_agree():
    keys = [("a",), ("b", "c")]
    by_map = ObservationNoise(in_keys=keys, std={"a": 0.1, ("b", "c"): 0.2})
    by_seq = ObservationNoise(in_keys=keys, std=[0.1, 0.2])
    assert [float(v) for v in by_map.stds.values()] == [float(v) for v in by_seq.stds.values()]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(in_keys=["a"], std=-0.1), "std"),
        (dict(in_keys=["a"], std=float("nan")), "std"),
        (dict(in_keys=["a", "b"], std=[0.1]), "std has 1 entries"),
        (dict(in_keys=["a"], std={"b": 0.1}), "missing"),
        (dict(in_keys=[], std=0.1), "in_keys"),
    ],
)
def test_noise_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ObservationNoise(**kwargs)


def test_noise_rejects_integer_entries():
    with pytest.raises(ValueError, match="floating-point"):
        ObservationNoise(in_keys=["a"], std=0.1)(TensorDict(a=torch.zeros(3, dtype=torch.long)))


def test_flip_rate_matches_probability_for_float_and_bool():
    flip = FootContactFlip(seed=0)
    assert flip.prob == layout.PAPER_CONTACT_FLIP_PROB
    td = flip(_zeros(50000))
    contact = td["proprio", "foot_contact"]
    assert set(contact.unique().tolist()) == {-0.5, 0.5}
    rate = (contact == -0.5).float().mean().item()
    assert rate == pytest.approx(0.05, abs=0.003)  # ~10 sigma of binomial noise on 200k flags

    flags = torch.rand(50000, 4, generator=torch.Generator().manual_seed(0)) < 0.5
    flipped = FootContactFlip(in_keys=["c"], prob=0.2, seed=0)(TensorDict(c=flags))["c"]
    assert flipped.dtype == torch.bool
    assert (flipped != flags).float().mean().item() == pytest.approx(0.2, abs=0.005)


def test_flip_custom_levels():
    values = torch.tensor([0.0, 1.0, 1.0])
    out = FootContactFlip(in_keys=["c"], prob=1.0, levels=(0.0, 1.0))(TensorDict(c=values))["c"]
    assert out.tolist() == [1.0, 0.0, 0.0]


@pytest.mark.parametrize("prob", [-0.1, 1.5, float("nan"), True])
def test_flip_rejects_prob_outside_unit_interval(prob):
    with pytest.raises(ValueError, match="prob"):
        FootContactFlip(prob=prob)


def test_seeded_transforms_repeat_exactly():
    def run(seed):
        stack = Compose(ObservationNoise.paper(seed=seed), FootContactFlip(seed=seed + 1))
        return [stack(_zeros(8)) for _ in range(3)]

    first, second, other = run(0), run(0), run(5)
    for a, b in zip(first, second):
        assert (a == b).all()
    assert not all((a == c).all() for a, c in zip(first, other))


def test_eval_does_not_switch_noise_off(mock_env_cls):
    noise, flip = ObservationNoise.paper(), FootContactFlip(prob=1.0)
    env = TransformedEnv(mock_env_cls(constant=True), Compose(noise, flip))  # TransformedEnv calls eval()
    assert not noise.training
    td = env.reset()
    assert td["proprio", "joint_vel"].abs().sum() > 0
    assert (td["proprio", "foot_contact"] == -0.5).all()


def test_disable_noise_gives_exact_identity(mock_env_cls):
    env = TransformedEnv(
        mock_env_cls(seed=3),
        Compose(ObservationNoise.paper(), FootContactFlip(prob=1.0)),
    )
    base = mock_env_cls(seed=3)
    with disable_noise(env):
        noisy_off = env.rollout(5)
    clean = base.rollout(5)  # the mock's observations do not depend on the actions
    for key in [*NOISY, ("proprio", "foot_contact")]:
        assert torch.equal(noisy_off[key], clean[key])
    # Restored on exit.
    assert env.transform[0].noise_enabled and env.transform[1].noise_enabled


def test_teacher_composition_passes_check_env_specs_and_collects(mock_env_cls):
    components = [(layout.PROPRIO_KEY, name) for name in layout.PROPRIO_KEYS]
    env = TransformedEnv(
        mock_env_cls(num_envs=3),
        Compose(
            ObservationNoise.paper(),
            FootContactFlip(),
            # sort=False: CatTensors sorts its in_keys alphabetically by default.
            CatTensors(in_keys=components, out_key="proprio_vec", del_keys=False, sort=False),
            CatFrames(N=layout.HISTORY_LEN, dim=-1, in_keys=["proprio_vec"], out_keys=["proprio_history"]),
        ),
    )
    check_env_specs(env)
    assert env.observation_spec["proprio_history"].shape == (3, layout.HISTORY_LEN * layout.PROPRIO_DIM)
    collector = Collector(env, policy=None, frames_per_batch=12, total_frames=24)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    assert batches[0]["next", "proprio_history"].shape[-1] == 480
    # With the noise off, the actor's vector is the layout-ordered concatenation.
    with disable_noise(env):
        td = env.rollout(3)
    expected = torch.cat([td[key] for key in components], -1)
    assert torch.equal(td["proprio_vec"], expected)
    assert torch.equal(td["proprio_history"][..., -layout.PROPRIO_DIM:], expected)


def test_noisy_out_keys_get_specs_and_pass_check_env_specs(mock_env_cls):
    env = TransformedEnv(
        mock_env_cls(),
        Compose(
            ObservationNoise.paper(out_prefix="actor_proprio"),
            FootContactFlip(out_keys=[("actor_proprio", "foot_contact")]),
        ),
    )
    check_env_specs(env)
    spec = env.observation_spec
    assert spec["actor_proprio", "joint_vel"].shape == spec["proprio", "joint_vel"].shape
    assert ("actor_proprio", "foot_contact") in spec.keys(True, True)


def test_clone_has_an_independent_generator():
    noise = ObservationNoise(in_keys=["a"], std=1.0, seed=0)
    noise(TensorDict(a=torch.zeros(4)))  # create the generator
    copy = noise.clone()
    a = noise(TensorDict(a=torch.zeros(4)))["a"]
    b = copy(TensorDict(a=torch.zeros(4)))["a"]
    assert torch.equal(a, b)  # same state at cloning time...
    a2 = noise(TensorDict(a=torch.zeros(4)))["a"]
    b2 = copy(TensorDict(a=torch.zeros(4)))["a"]
    assert torch.equal(a2, b2)  # ...advanced separately (a shared stream would differ)
    assert not torch.equal(a, a2)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_noise_and_flip_on_cuda():
    td = _zeros(1000).to("cuda")
    stack = Compose(ObservationNoise.paper(seed=0), FootContactFlip(seed=0)).to("cuda")
    out = stack(td)
    assert out["proprio", "joint_vel"].device.type == "cuda"
    assert out["proprio", "joint_vel"].std().item() == pytest.approx(0.075, rel=0.1)
