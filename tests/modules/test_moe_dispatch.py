"""The sparse MoE's dispatch (parkour_torchrl/modules/moe_dispatch.py): grouped by expert, equal to every expert run."""

import pytest
import torch

from parkour_torchrl.modules import SparseMoE
from parkour_torchrl.modules.moe import dense_moe_reference
from parkour_torchrl.modules.moe_dispatch import ExpertWorkspace, dispatch_plan, experts_dispatch
from tests.modules.test_moe import _randomise_gating


@pytest.mark.parametrize("tokens, k, num_experts", [(1, 1, 1), (9, 2, 4), (500, 4, 16)])
def test_dispatch_plan_is_a_stable_sort_of_the_pairs_by_expert(tokens, k, num_experts):
    torch.manual_seed(tokens)
    top_experts = torch.stack([torch.randperm(num_experts)[:k] for _ in range(tokens)])
    position, token_of_row, counts = dispatch_plan(top_experts, num_experts)
    order = torch.sort(top_experts.reshape(-1), stable=True).indices  # pair t * k + j, grouped by expert
    assert counts == torch.bincount(top_experts.reshape(-1), minlength=num_experts).tolist()
    assert torch.equal(token_of_row, order // k)
    assert torch.equal(position.reshape(-1)[order], torch.arange(tokens * k))


@pytest.mark.parametrize("grad", [False, True])
def test_experts_dispatch_is_the_gate_weighted_sum_of_the_selected_experts(grad):
    torch.manual_seed(0)
    weight, bias = torch.randn(5, 6, 3), torch.randn(5, 3)
    x = torch.randn(40, 6)
    top_experts = torch.stack([torch.randperm(5)[:2] for _ in range(40)])
    top_gates = torch.rand(40, 2)
    expected = sum(top_gates[:, j, None] * (torch.einsum("ti,tio->to", x, weight[top_experts[:, j]])
                                            + bias[top_experts[:, j]]) for j in range(2))
    with torch.set_grad_enabled(grad):  # without autograd: the CPU workspace
        y = experts_dispatch(x, weight, bias, top_gates, top_experts, ExpertWorkspace())
    torch.testing.assert_close(y, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("batch", [1, 7, 64, 6000, 8192])
@pytest.mark.parametrize("training", [False, True])
def test_dispatch_equals_dense_reference(batch, training):
    torch.manual_seed(batch)
    moe = SparseMoE(24, 20, num_experts=16, top_k=4).train(training)
    _randomise_gating(moe)
    with torch.no_grad():
        moe.w_gate[0, 5] = -100.0  # expert 5 receives no token
    x = torch.randn(batch, 24)
    x[:, 0] = 1.0
    x.requires_grad_(True)
    noise = torch.randn(batch, 16) if training else None
    y, gates, aux = moe(x, noise=noise)
    y_ref, gates_ref, aux_ref = dense_moe_reference(moe, x, noise=noise)
    assert gates[..., 5].count_nonzero() == 0
    torch.testing.assert_close(y, y_ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(gates, gates_ref)
    cotangent = torch.randn_like(y)
    params = [x, moe.w_gate, moe.w_noise, moe.weight, moe.bias]
    grads = torch.autograd.grad((y * cotangent).sum() + aux, params, allow_unused=True)
    grads_ref = torch.autograd.grad((y_ref * cotangent).sum() + aux_ref, params, allow_unused=True)
    for name, g, g_ref in zip(["x", "w_gate", "w_noise", "weight", "bias"], grads, grads_ref):
        if g_ref is None:
            assert g is None or torch.count_nonzero(g) == 0, name
            continue
        # Weight gradients sum over thousands of tokens: 1e-5 relative to their scale
        # (both implementations are that close to a float64 evaluation).
        scale = max(1.0, g_ref.abs().max().item())
        error = (g - g_ref).abs().max().item()
        assert error <= 1e-5 * scale, f"gradient of {name}: error {error} at scale {scale}"


def test_no_grad_path_equals_grad_path():
    moe = SparseMoE(24, 20).eval()
    _randomise_gating(moe)
    x = torch.randn(300, 24)
    with torch.inference_mode():
        y_fast = moe(x)[0]
    torch.testing.assert_close(moe(x)[0], y_fast, atol=1e-6, rtol=1e-6)


def test_cpu_workspace_reuse_across_sizes_and_grad_modes():
    moe = SparseMoE(24, 20, num_experts=8, top_k=2).eval()
    _randomise_gating(moe)
    inputs = [torch.randn(n, 24) for n in (500, 40, 500, 3)]
    expected = [dense_moe_reference(moe, x)[0] for x in inputs]
    outputs = []
    for i, x in enumerate(inputs):
        context = torch.inference_mode() if i % 2 == 0 else torch.no_grad()
        with context:
            outputs.append(moe(x)[0])
    # An earlier output must not be overwritten by a later call's buffers.
    for y, y_ref in zip(outputs, expected):
        torch.testing.assert_close(y, y_ref, atol=1e-5, rtol=1e-5)
    moe.release_workspace()
    with torch.no_grad():
        torch.testing.assert_close(moe(inputs[0])[0], expected[0], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("threads, num_experts", [(2, 16), (3, 16), (4, 3)])
def test_threaded_cpu_inference_equals_dense_reference(threads, num_experts):
    # Without autograd, large batches run the experts on `threads` threads (one
    # contiguous share of experts each); more threads than experts leaves some idle.
    torch.manual_seed(threads)
    moe = SparseMoE(24, 20, num_experts=num_experts, top_k=2).eval()
    _randomise_gating(moe)
    with torch.no_grad():
        moe.w_gate[0, 1] = -100.0  # expert 1 receives no token
    x = torch.randn(6000, 24)
    x[:, 0] = 1.0
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.inference_mode():
            y, gates, _ = moe(x)
        assert torch.get_num_threads() == threads  # the caller's setting is restored
    finally:
        torch.set_num_threads(previous)
    assert gates[:, 1].count_nonzero() == 0
    torch.testing.assert_close(y, dense_moe_reference(moe, x)[0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(y, moe(x)[0], atol=1e-6, rtol=1e-6)  # the autograd path


def _autograd_blocks_dispatch(x, weight, bias, top_gates, top_experts):
    # The autograd path as it was (3d77769): per-expert matmuls concatenated, then the combine.
    num_pairs = top_experts.numel()
    position, token_of_row, counts = dispatch_plan(top_experts, weight.shape[0])
    rows = x.index_select(0, token_of_row)
    blocks = [b @ w for b, w, c in zip(rows.split(counts), weight.unbind(0), counts) if c]
    expert_out = torch.cat([*blocks, bias])
    bags = torch.cat((position, top_experts + num_pairs), dim=1)
    return torch.nn.functional.embedding_bag(bags, expert_out, per_sample_weights=top_gates.repeat(1, 2), mode="sum")


def _teacher_sized_call(tokens=1536, num_experts=16, k=4, width=256):
    # the teacher's PPO minibatch through its MoE: 1536 tokens, top 4 of 16 experts of 256 x 256
    torch.manual_seed(tokens)
    x = torch.randn(tokens, width, requires_grad=True)
    weight = (torch.randn(num_experts, width, width) / width**0.5).requires_grad_()
    bias = torch.randn(num_experts, width, requires_grad=True)
    logits = torch.randn(tokens, num_experts)
    logits[:, 3] = -100.0  # expert 3 receives no token: a zero weight gradient
    top_logits, top_experts = logits.topk(k, dim=-1)
    top_gates = top_logits.softmax(-1).requires_grad_()
    return x, weight, bias, top_gates, top_experts


@pytest.mark.parametrize("threads", [1, 2])
def test_autograd_path_gives_the_bits_of_autograds_concatenated_blocks(threads):
    # 6144 pairs: from _MIN_THREADED_PAIRS on, two threads share the experts forward and backward
    x, weight, bias, top_gates, top_experts = _teacher_sized_call()
    cotangent = torch.randn(x.shape[0], weight.shape[2])
    inputs = [x, weight, bias, top_gates]
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        results = []
        for dispatch in (_autograd_blocks_dispatch, lambda *a: experts_dispatch(*a, ExpertWorkspace())):
            y = dispatch(x, weight, bias, top_gates, top_experts)
            results.append((y, *torch.autograd.grad((y * cotangent).sum(), inputs)))
        assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(previous)
    for name, old, new in zip(["y", "x", "weight", "bias", "gates"], *results):
        assert torch.equal(old, new), f"{name}: max difference {(old - new).abs().max().item()}"
    assert torch.count_nonzero(results[1][2][3]) == 0  # the expert without tokens


def test_autograd_path_copies_no_block_of_expert_rows():
    # The expert outputs (6160 x 256 floats here) and their gradients are written in
    # place: no concatenation forward, none (nor a stack of the weight gradients) backward.
    from torch.utils._python_dispatch import TorchDispatchMode

    x, weight, bias, top_gates, top_experts = _teacher_sized_call()
    copies = []

    class _Copies(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if func in (torch.ops.aten.cat.default, torch.ops.aten.stack.default) and out.numel() >= weight[0].numel():
                copies.append((str(func), tuple(out.shape)))
            return out

    with _Copies():
        y = experts_dispatch(x, weight, bias, top_gates, top_experts, ExpertWorkspace())
        y.sum().backward()
    assert copies == []
