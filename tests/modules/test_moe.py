import math

import pytest
import torch

from parkour_torchrl.modules import SparseMoE
from parkour_torchrl.modules.moe import cv_squared


def _randomise_gating(moe: SparseMoE, scale: float = 0.5, seed: int = 0) -> None:
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        moe.w_gate.copy_(torch.randn(moe.w_gate.shape, generator=gen) * scale)
        moe.w_noise.copy_(torch.randn(moe.w_noise.shape, generator=gen) * scale)


def test_state_dict_layout_and_zero_init():
    moe = SparseMoE(10, 7, num_experts=5, top_k=2)
    shapes = {k: tuple(v.shape) for k, v in moe.state_dict().items()}
    assert shapes == {"w_gate": (10, 5), "w_noise": (10, 5), "weight": (5, 10, 7), "bias": (5, 7)}
    assert torch.count_nonzero(moe.w_gate) == 0 and torch.count_nonzero(moe.w_noise) == 0


def test_zero_init_eval_gates_are_uniform_over_k():
    moe = SparseMoE(12, 8, num_experts=16, top_k=4).eval()
    _, gates, _ = moe(torch.randn(9, 12))
    assert ((gates > 0).sum(-1) == 4).all()
    nonzero = gates[gates > 0]
    torch.testing.assert_close(nonzero, torch.full_like(nonzero, 0.25))


@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("lead", [(1,), (7,), (2, 3, 5)])
def test_gates_exactly_k_nonzero_summing_to_one(training, lead):
    moe = SparseMoE(12, 8, num_experts=6, top_k=3).train(training)
    _randomise_gating(moe)
    y, gates, aux = moe(torch.randn(*lead, 12))
    assert y.shape == (*lead, 8) and gates.shape == (*lead, 6) and aux.shape == ()
    assert ((gates > 0).sum(-1) == 3).all()
    torch.testing.assert_close(gates.sum(-1), torch.ones(lead))


def test_gating_is_softmax_of_the_top_k_clean_logits_in_eval():
    moe = SparseMoE(6, 4, num_experts=5, top_k=2).eval()
    _randomise_gating(moe)
    x = torch.randn(11, 6)
    _, gates, _ = moe(x)
    logits = x @ moe.w_gate
    values, index = logits.topk(2, dim=-1)
    expected = torch.zeros_like(logits).scatter(1, index, torch.softmax(values, -1))
    torch.testing.assert_close(gates, expected)


def test_aux_loss_matches_hand_computation():
    # Two experts, top 1: feature 0 routes tokens; 3 tokens go to expert 0, 1 to expert 1.
    moe = SparseMoE(2, 3, num_experts=2, top_k=1, importance_weight=0.1).eval()
    with torch.no_grad():
        moe.w_gate.copy_(torch.tensor([[1.0, -1.0], [0.0, 0.0]]))
    x = torch.tensor([[1.0, 0.0], [2.0, 0.0], [0.5, 0.0], [-1.0, 0.0]])
    _, gates, aux = moe(x)
    importance = gates.sum(0)
    torch.testing.assert_close(importance, torch.tensor([3.0, 1.0]))
    # population variance 1, mean 2: CV^2 = 1 / 4.
    torch.testing.assert_close(aux, torch.tensor(0.1 * 0.25))


def test_aux_loss_general_formula_and_load_term_in_eval():
    moe = SparseMoE(8, 4, num_experts=6, top_k=2, importance_weight=0.3, load_weight=0.7).eval()
    _randomise_gating(moe)
    x = torch.randn(50, 8)
    _, gates, aux = moe(x)
    importance = gates.sum(0)
    counts = (gates > 0).sum(0).float()

    def cv2(v):
        mean = v.mean()
        return ((v - mean) ** 2).mean() / (mean**2 + 1e-10)

    torch.testing.assert_close(aux, 0.3 * cv2(importance) + 0.7 * cv2(counts))


def test_cv_squared_population_variance():
    torch.testing.assert_close(cv_squared(torch.tensor([1.0, 3.0])), torch.tensor(0.25))
    assert cv_squared(torch.tensor([5.0])) == 0


def test_noise_only_in_training():
    moe = SparseMoE(8, 4, num_experts=8, top_k=2)
    x = torch.randn(64, 8)
    moe.eval()
    y1, g1, _, n1 = moe(x, return_noise=True)
    y2, g2, _ = moe(x)
    assert torch.equal(y1, y2) and torch.equal(g1, g2)
    assert torch.count_nonzero(n1) == 0 and moe.last_noise is None
    moe.train()
    _, g3, _, n3 = moe(x, return_noise=True)
    _, g4, _ = moe(x)
    assert torch.count_nonzero(n3) == n3.numel() and moe.last_noise is not None
    assert not torch.equal(g3, g4)  # zero w_gate: only the noise routes
    plain = SparseMoE(8, 4, num_experts=8, top_k=2, noisy_gating=False).train()
    assert torch.equal(plain(x)[1], plain(x)[1])


@pytest.mark.parametrize("activation,std", [("softplus", math.log(2.0)), ("softmax", 1 / 8)])
def test_noise_std_activation_at_zero_init(activation, std):
    moe = SparseMoE(8, 4, num_experts=8, top_k=3, noise_activation=activation).train()
    x = torch.randn(20, 8)
    noise = torch.randn(20, 8)
    _, gates, _ = moe(x, noise=noise)
    values, index = (noise * std).topk(3, dim=-1)
    expected = torch.zeros_like(noise).scatter(1, index, torch.softmax(values, -1))
    torch.testing.assert_close(gates, expected)


def test_recorded_noise_replays_exactly():
    moe = SparseMoE(16, 8, num_experts=8, top_k=2).train()
    _randomise_gating(moe, scale=0.2)
    x = torch.randn(4, 30, 16)
    y1, g1, a1, noise = moe(x, return_noise=True)
    assert noise.shape == (4, 30, 8)
    y2, g2, a2 = moe(x, noise=noise)
    assert torch.equal(y1, y2) and torch.equal(g1, g2) and torch.equal(a1, a2)
    y3, _, _ = moe(x)
    assert not torch.equal(y1, y3)


def test_gradients_reach_gating_and_only_selected_experts():
    moe = SparseMoE(8, 5, num_experts=8, top_k=2, importance_weight=0.1).train()
    _randomise_gating(moe)
    x = torch.randn(6, 8)
    x[:, 0] = 1.0
    with torch.no_grad():
        moe.w_gate[0, 3] = -100.0  # expert 3 is never selected
        moe.w_gate[0, 6] = -100.0
    y, gates, aux = moe(x)
    (y.square().sum() + aux).backward()
    used = (gates > 0).any(0)
    assert not used[3] and not used[6] and used.sum() >= 2
    assert moe.w_gate.grad.abs().sum() > 0 and moe.w_noise.grad.abs().sum() > 0
    weight_grad = moe.weight.grad.abs().sum((1, 2))
    bias_grad = moe.bias.grad.abs().sum(1)
    assert (weight_grad[used] > 0).all() and (bias_grad[used] > 0).all()
    assert (weight_grad[~used] == 0).all() and (bias_grad[~used] == 0).all()


def test_leading_dims_match_flat_batch():
    moe = SparseMoE(10, 6, num_experts=4, top_k=2).eval()
    _randomise_gating(moe)
    x = torch.randn(2, 3, 5, 10)
    y, gates, _ = moe(x)
    y_flat, gates_flat, _ = moe(x.reshape(-1, 10))
    torch.testing.assert_close(y, y_flat.reshape(2, 3, 5, 6))
    torch.testing.assert_close(gates, gates_flat.reshape(2, 3, 5, 4))


def test_active_parameters():
    moe = SparseMoE(256, 256, num_experts=16, top_k=4)
    assert moe.active_parameters == 2 * 256 * 16 + 4 * (256 * 256 + 256)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(num_experts=4, top_k=5), "top_k"),
        (dict(num_experts=4, top_k=0), "top_k"),
        (dict(noise_activation="relu"), "noise_activation"),
        (dict(importance_weight=-1.0), "importance_weight"),
    ],
)
def test_bad_construction_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SparseMoE(8, 8, **kwargs)


def test_bad_input_raises():
    moe = SparseMoE(8, 8, num_experts=4, top_k=2)
    with pytest.raises(ValueError, match="in_features=8"):
        moe(torch.randn(3, 9))
    with pytest.raises(ValueError, match="noise shape"):
        moe(torch.randn(3, 8), noise=torch.randn(3, 5))
    plain = SparseMoE(8, 8, num_experts=4, top_k=2, noisy_gating=False)
    with pytest.raises(ValueError, match="noisy_gating"):
        plain(torch.randn(3, 8), noise=torch.randn(3, 4))


@pytest.mark.slow
def test_torch_compile_matches_eager():
    moe = SparseMoE(32, 24, num_experts=8, top_k=2)
    _randomise_gating(moe)
    compiled = torch.compile(moe)
    x = torch.randn(64, 32)
    noise = torch.randn(64, 8)
    torch.testing.assert_close(compiled(x, noise=noise)[0], moe(x, noise=noise)[0], atol=1e-5, rtol=1e-5)
    moe.eval()
    torch.testing.assert_close(compiled(x)[0], moe(x)[0], atol=1e-5, rtol=1e-5)


def test_smooth_load_is_an_unbiased_estimate_of_top_k_frequency():
    # Shazeer's load: sum over tokens of P(expert in top k | the other experts' noise).
    # Over many noise draws of one token it must match the observed top-k frequency.
    torch.manual_seed(0)
    moe = SparseMoE(4, 3, num_experts=6, top_k=2, importance_weight=0.0, load_weight=1.0).train()
    _randomise_gating(moe, scale=0.7)
    draws = 40000
    x = torch.randn(1, 4).expand(draws, 4)
    clean = x @ moe.w_gate
    std = torch.nn.functional.softplus(x @ moe.w_noise)
    noisy = clean + torch.randn(draws, 6) * std
    top_logits, top_experts = noisy.topk(3, dim=-1)
    with torch.no_grad():
        load = moe._smooth_load(clean, noisy, std, top_logits)
    frequency = torch.zeros(6).index_add_(0, top_experts[:, :2].reshape(-1), torch.ones(2 * draws))
    torch.testing.assert_close(load / draws, frequency / draws, atol=0.01, rtol=0)


def test_load_loss_has_gradient_through_the_noise_std():
    moe = SparseMoE(8, 4, num_experts=6, top_k=2, importance_weight=0.0, load_weight=1.0).train()
    _randomise_gating(moe)
    _, _, aux = moe(torch.randn(200, 8))
    aux.backward()
    assert aux > 0 and moe.w_noise.grad.abs().sum() > 0 and moe.w_gate.grad.abs().sum() > 0
