"""The sparse MoE's dispatch: each token's top-k experts, run as one matmul per expert.

:func:`experts_dispatch` groups the (token, selected expert) pairs by expert
(:func:`dispatch_plan`, a stable counting sort), gathers their input rows once, runs
each expert's matmul on its contiguous block and sums the gate-weighted outputs, biases
included, in one ``embedding_bag``; :func:`experts_single` is the one-token fast path.
With autograd the expert blocks are one :class:`torch.autograd.Function` that writes
every block in place (no concatenation forward, no stack backward) and, on CPU, shares
the experts among the helper threads forward and backward as inference does.
Without autograd on CPU the blocks live in an :class:`ExpertWorkspace` kept between
calls and, for large calls, run on a few helper threads (:func:`experts_on_threads`).
:class:`~parkour_torchrl.modules.moe.SparseMoE` routes the tokens and calls these.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Sequence

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

__all__ = ["ExpertWorkspace", "dispatch_plan", "experts_dispatch", "experts_on_threads", "experts_single"]


class ExpertWorkspace:
    """CPU buffers for the gathered rows and the expert outputs, kept between calls.

    Why: on CPU a fresh (tokens * top_k, features) temporary is a fresh mmap'd
    block (glibc returns large blocks to the OS on free), and first-touch page
    faults cost more than the gather itself (profiled: 2x on the layer at batch
    6000). CUDA's caching allocator already reuses memory, so this is CPU only,
    without autograd only. Not thread-safe: one module, one caller at a time.

    Examples:
        >>> import torch
        >>> workspace = ExpertWorkspace()
        >>> like = torch.zeros(1)
        >>> a = workspace.get("rows", 4, 3, like)
        >>> b = workspace.get("rows", 2, 3, like)  # smaller: a view of the same buffer
        >>> a.shape, b.shape, a.data_ptr() == b.data_ptr()
        (torch.Size([4, 3]), torch.Size([2, 3]), True)
    """

    def __init__(self) -> None:
        self._buffers: dict[str, torch.Tensor] = {}

    def get(self, name: str, rows: int, cols: int, like: torch.Tensor) -> torch.Tensor:
        """A (rows, cols) view of buffer ``name``, of ``like``'s dtype and device, grown as needed."""
        needed = rows * cols
        buffer = self._buffers.get(name)
        if buffer is None or buffer.numel() < needed or buffer.dtype != like.dtype or buffer.device != like.device:
            with torch.inference_mode(False):  # a normal tensor: usable in and outside inference mode
                buffer = torch.empty(needed, dtype=like.dtype, device=like.device)
            self._buffers[name] = buffer
        return buffer[:needed].view(rows, cols)

    def clear(self) -> None:
        """Free the buffers (they regrow on demand)."""
        self._buffers.clear()


def dispatch_plan(top_experts: torch.Tensor, num_experts: int) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
    """Where each (token, slot) pair goes when the pairs are grouped by expert.

    Args:
        top_experts: (tokens, k) the experts selected for each token.
        num_experts: the number of experts.

    Returns:
        ``(position, token_of_row, counts)``: ``position[t, j]`` is the row of
        pair ``(t, j)`` in the expert-grouped layout, ``token_of_row[r]`` the token
        whose input fills row ``r``, ``counts[e]`` the block size of expert ``e``.
        Within a block tokens keep their order, as a stable sort by expert would give
        (so the sums are deterministic).

    Examples:
        >>> import torch
        >>> position, token_of_row, counts = dispatch_plan(torch.tensor([[2, 0], [0, 1]]), 3)
        >>> position.tolist(), token_of_row.tolist(), counts
        ([[3, 0], [1, 2]], [0, 1, 1, 0], [2, 1, 1])
    """
    # Why not ``sort``: with 16 experts a counting sort (a running count per expert
    # over a (experts, tokens) mask) is 2x cheaper than the comparison sort of the
    # flattened pairs on CPU, and yields both index maps without a scatter of the
    # sort's permutation (measured at batch 6000: 0.7 ms against 1.4 ms).
    num_tokens, k = top_experts.shape
    index_dtype = torch.int32 if num_tokens * k < 2**31 else torch.int64
    selected = top_experts.new_zeros(num_experts, num_tokens, dtype=index_dtype)
    selected.scatter_(0, top_experts.t(), 1)
    running = selected.cumsum(1, dtype=index_dtype)
    counts = running[:, -1].clone()  # a copy: running is shifted in place below
    first_row = counts.cumsum(0, dtype=index_dtype) - counts
    running += (first_row - 1).unsqueeze(1)
    token = torch.arange(num_tokens, device=top_experts.device)
    position = running.view(-1)[top_experts * num_tokens + token.unsqueeze(1)].long()
    token_of_row = torch.empty(num_tokens * k, dtype=torch.long, device=top_experts.device)
    token_of_row.scatter_(0, position.view(-1), token.repeat_interleave(k))
    return position, token_of_row, counts.tolist()


def experts_single(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, top_gates: torch.Tensor,
                   top_experts: torch.Tensor) -> torch.Tensor:
    """The mixture for one token ``x`` (1, in): its k experts' weights are views (no copy), k small matmuls."""
    y = None
    for slot, expert in enumerate(top_experts[0].tolist()):
        contrib = torch.addmm(bias[expert : expert + 1], x, weight[expert])
        contrib = contrib * top_gates[:, slot : slot + 1]
        y = contrib if y is None else y + contrib
    return y


def experts_dispatch(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, top_gates: torch.Tensor,
                     top_experts: torch.Tensor, workspace: ExpertWorkspace) -> torch.Tensor:
    """``y[t] = sum_j top_gates[t, j] * (x[t] @ weight[e] + bias[e])``, ``e = top_experts[t, j]``, for tokens ``x`` (n, in).

    Only the selected experts' matmuls run; an expert that receives no token costs
    nothing and gets no gradient. The block sizes are read on the host: one device
    synchronisation per call on CUDA. Without autograd on CPU the blocks live in
    ``workspace``, and from 4096 pairs on, with more than one intra-op thread, run on
    :func:`experts_on_threads`; with autograd on CPU the same threshold shares the
    experts' forward and backward matmuls among those threads (:class:`_ExpertBlocks`).
    """
    num_tokens, k = top_experts.shape
    num_experts, in_features, out_features = weight.shape
    num_pairs = num_tokens * k
    position, token_of_row, counts = dispatch_plan(top_experts, num_experts)
    # Whole-batch kernels rather than per-expert ones: every parallel kernel ends in
    # a thread barrier, and on a CPU shared with other processes each barrier can
    # cost a scheduler time slice (measured there: 3x slower with per-expert
    # gathers, equal on an idle core).
    # The experts' biases ride along as num_experts extra rows after the expert
    # outputs, so the combine below adds sum_j G_j b_j in the same pass instead of
    # a separate (tokens, experts) @ (experts, features) matmul over the output.
    use_workspace = not torch.is_grad_enabled() and x.device.type == "cpu"
    if use_workspace:
        rows = workspace.get("rows", num_pairs, in_features, x)
        expert_out = workspace.get("expert_out", num_pairs + num_experts, out_features, x)
        threads = torch.get_num_threads()
        if threads > 1 and num_pairs >= _MIN_THREADED_PAIRS:
            experts_on_threads(x, token_of_row, weight, counts, rows, expert_out, threads)
        else:
            torch.index_select(x, 0, token_of_row, out=rows)
            start = 0
            for expert, count in enumerate(counts):
                if count:
                    stop = start + count
                    torch.mm(rows[start:stop], weight[expert], out=expert_out[start:stop])
                    start = stop
        expert_out[num_pairs:].copy_(bias)
    else:
        expert_out = _ExpertBlocks.apply(x, weight, bias, token_of_row, counts)
    # Combine: y[t] = sum_j G[t, j] * (expert_out[position of (t, j)] + b[e_tj]),
    # exactly embedding_bag(sum, per_sample_weights): one pass that fuses the gate
    # scaling, the gather and the sum, without the atomics of a scatter-add
    # (measured 2x faster than mul_ + index_add_ on CPU).
    bags = torch.cat((position, top_experts + num_pairs), dim=1)
    return F.embedding_bag(bags, expert_out, per_sample_weights=top_gates.repeat(1, 2), mode="sum")


class _ExpertBlocks(torch.autograd.Function):
    """``out[block e] = x[token_of_row[block e]] @ weight[e]``, then the biases as ``num_experts`` more rows.

    What ``torch.cat([rows.split(counts)[e] @ weight[e] ...] + [bias])`` computes, with
    the same matmuls forward and backward (so the same numbers: checked bit for bit in
    tests/modules/test_moe_dispatch.py), but each block written in place: autograd's
    version concatenates the blocks forward (6160 x 256 floats in the teacher's PPO
    minibatch), and its backward concatenates the row gradients (split) and stacks the
    weight gradients (unbind): 17 MB of copies per minibatch, 12% of the MoE layer's
    forward and backward on one CPU thread (measured 2026-12-24). From
    ``_MIN_THREADED_PAIRS`` pairs on CPU with more than one intra-op thread the experts
    are shared among threads as in :func:`experts_on_threads`, one hand-off per pass
    instead of one OpenMP region per matmul (single-threaded MKL gives these shapes the
    same bits as two threads).
    """

    @staticmethod
    def forward(ctx, x, weight, bias, token_of_row, counts):
        num_pairs = token_of_row.numel()
        num_experts, _, out_features = weight.shape
        rows = x.new_empty(num_pairs, x.shape[1])
        out = x.new_empty(num_pairs + num_experts, out_features)
        threads = _expert_threads(x, num_pairs)
        if threads > 1:
            experts_on_threads(x, token_of_row, weight, counts, rows, out, threads)
        else:
            torch.index_select(x, 0, token_of_row, out=rows)
            bounds = _bounds(counts)
            for expert in range(num_experts):
                start, stop = bounds[expert], bounds[expert + 1]
                if stop > start:
                    torch.mm(rows[start:stop], weight[expert], out=out[start:stop])
        out[num_pairs:].copy_(bias)
        ctx.save_for_backward(rows, weight, token_of_row)
        ctx.counts, ctx.x_shape, ctx.bias_dtype = counts, x.shape, bias.dtype
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out):
        rows, weight, token_of_row = ctx.saved_tensors
        need_x, need_weight, need_bias = ctx.needs_input_grad[:3]
        num_pairs = rows.shape[0]
        grad_out = grad_out.contiguous()
        grad_rows = rows.new_empty(rows.shape) if need_x else None
        grad_weight = weight.new_empty(weight.shape) if need_weight else None
        bounds = _bounds(ctx.counts)
        threads = _expert_threads(rows, num_pairs)
        groups = _expert_groups(bounds, threads) if threads > 1 else [range(len(ctx.counts))]
        _share_experts(_expert_grads, groups, threads, grad_out, rows, weight, bounds, grad_rows, grad_weight)
        grad_x = grad_bias = None
        if need_x:  # what autograd does for index_select (index_select_backward)
            grad_x = grad_rows.new_zeros(ctx.x_shape).index_add_(0, token_of_row, grad_rows)
        if need_bias:
            grad_bias = grad_out[num_pairs:].to(ctx.bias_dtype, copy=True)
        return grad_x, grad_weight, grad_bias, None, None


def _expert_grads(grad_out: torch.Tensor, rows: torch.Tensor, weight: torch.Tensor, bounds: Sequence[int],
                  experts: range, grad_rows: torch.Tensor | None, grad_weight: torch.Tensor | None) -> None:
    # autograd's MmBackward for row-major operands: grad @ W.T and rows.T @ grad
    for expert in experts:
        start, stop = bounds[expert], bounds[expert + 1]
        if stop == start:
            if grad_weight is not None:
                grad_weight[expert].zero_()  # no token: a zero gradient, as unbind's backward gives
            continue
        block = grad_out[start:stop]
        if grad_rows is not None:
            torch.mm(block, weight[expert].t(), out=grad_rows[start:stop])
        if grad_weight is not None:
            torch.mm(rows[start:stop].t(), block, out=grad_weight[expert])


# ------------------------------------------------------------- CPU expert threads
# Why hand-written threads: every torch.mm is an OpenMP parallel region of its own,
# and each region pays a wake-up of the sleeping OpenMP workers and a barrier (costly
# with OMP_WAIT_POLICY=PASSIVE and on a CPU shared with other processes). Measured on
# the 2-core machine: 16 expert matmuls of ~1500 x 256 x 256 took 27.8 ms in a loop
# against 21.5 ms for one matmul of all their rows. Giving each of T threads a
# contiguous share of the experts (balanced by rows), each gathering its experts'
# input rows and running their matmuls single-threaded, makes one hand-off per call
# instead of one region per kernel, and each expert's gathered block is still in the
# core's cache when its matmul reads it (MoE actor at batch 6000: 0.81-0.97 of the
# time of the per-expert loop, paired, under PASSIVE, default and ACTIVE wait policies).
_MIN_THREADED_PAIRS = 4096  # not tuned: smaller calls keep the plain loop
_expert_pool: ThreadPoolExecutor | None = None
_expert_pool_key: tuple[int, int] | None = None  # (pid, workers): a forked child needs its own threads
_expert_pool_lock = threading.Lock()


def _single_thread_worker() -> None:
    torch.set_num_threads(1)


def _expert_workers(count: int) -> ThreadPoolExecutor:
    global _expert_pool, _expert_pool_key
    with _expert_pool_lock:
        key = (os.getpid(), count)
        if _expert_pool_key != key:
            # a pool inherited through fork has no threads in the child: never reuse it
            if _expert_pool is not None and _expert_pool_key[0] == key[0]:
                _expert_pool.shutdown(wait=True)
            _expert_pool = ThreadPoolExecutor(count, thread_name_prefix="sparse-moe", initializer=_single_thread_worker)
            _expert_pool_key = key
        return _expert_pool


def _gather_and_multiply(x: torch.Tensor, token_of_row: torch.Tensor, weight: torch.Tensor,
                         bounds: Sequence[int], experts: range, rows: torch.Tensor, out: torch.Tensor) -> None:
    with torch.no_grad():  # also on the caller's thread, where autograd may be on
        for expert in experts:
            start, stop = bounds[expert], bounds[expert + 1]
            if stop > start:
                torch.index_select(x, 0, token_of_row[start:stop], out=rows[start:stop])
                torch.mm(rows[start:stop], weight[expert], out=out[start:stop])


def experts_on_threads(x: torch.Tensor, token_of_row: torch.Tensor, weight: torch.Tensor,
                       counts: Sequence[int], rows: torch.Tensor, out: torch.Tensor, threads: int) -> None:
    """``out[block e] = x[token_of_row[block e]] @ weight[e]`` for every expert, on ``threads`` threads.

    Each thread gathers and multiplies a contiguous share of the experts, balanced by
    rows, single-threaded (helper threads shared by every layer of this process,
    rebuilt in a forked child); the caller's thread count is restored.
    """
    bounds = _bounds(counts)
    _share_experts(_gather_and_multiply, _expert_groups(bounds, threads), threads,
                   x, token_of_row, weight, bounds, rows, out)


def _bounds(counts: Sequence[int]) -> list[int]:
    bounds = [0]
    for count in counts:
        bounds.append(bounds[-1] + count)
    return bounds


def _expert_threads(like: torch.Tensor, num_pairs: int) -> int:
    """The threads to share the experts among: the intra-op count on CPU for large calls, else 1."""
    threads = torch.get_num_threads()
    return threads if like.device.type == "cpu" and threads > 1 and num_pairs >= _MIN_THREADED_PAIRS else 1


def _expert_groups(bounds: Sequence[int], threads: int) -> list[range]:
    """Contiguous shares of the experts, one per thread, cut nearest to equal rows."""
    groups, first, experts = [], 0, len(bounds) - 1
    for t in range(1, threads + 1):
        target = bounds[-1] * t / threads
        last = first
        while last < experts and (t == threads or abs(bounds[last + 1] - target) <= abs(bounds[last] - target)):
            last += 1
        groups.append(range(first, last))
        first = last
    return groups


def _share_experts(work, groups: Sequence[range], threads: int, *args) -> None:
    """``work(*args[:4], group, *args[4:])`` for every group: the first on this thread, the others on helpers."""
    if len(groups) == 1:
        work(*args[:4], groups[0], *args[4:])
        return
    workers = _expert_workers(threads - 1)
    futures: list[Future] = [
        workers.submit(_no_grad, work, *args[:4], group, *args[4:]) for group in groups[1:] if len(group)
    ]
    torch.set_num_threads(1)
    try:
        work(*args[:4], groups[0], *args[4:])
    finally:
        torch.set_num_threads(threads)
        for future in futures:  # every worker is done with the buffers before they are read or reused
            future.exception()
    for future in futures:
        future.result()


def _no_grad(work, *args) -> None:
    with torch.no_grad():  # grad mode is thread-local: a worker starts with it on
        work(*args)
