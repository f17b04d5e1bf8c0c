"""Sparsely gated mixture of experts (Shazeer et al. 2017) with real conditional compute.

The layer of the paper's actor: noisy top-k gating over ``num_experts`` affine experts,
of which only the ``top_k`` selected per token are evaluated.

Why this is hand-written: neither torch nor TorchRL ships a sparse MoE layer. torch
has a grouped matmul (``torch.nn.functional.grouped_mm``), but it targets bf16 on CUDA:
on CPU float32 it runs the same per-group matmuls (timed equal to the loop here), its
``torch.compile`` path accepts bf16 only, and it needs 16-byte aligned strides. The
dispatch here is "sort tokens by expert, then one dense matmul per expert", which runs
for any shape, dtype and device.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

__all__ = ["SparseMoE", "SparseMoEModule", "cv_squared", "dense_moe_reference"]


_NOISE_ACTIVATIONS = ("softplus", "softmax")


def cv_squared(x: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """Squared coefficient of variation of a 1-D tensor: ``var(x) / (mean(x)**2 + eps)``.

    The variance is the population variance (divide by ``n``), as in Shazeer's
    reference implementation (``tf.nn.moments`` in tensor2tensor). A single-element
    tensor has no spread and gives 0.

    Args:
        x: a 1-D tensor, e.g. the per-expert importance of a batch.
        eps: added to the squared mean to avoid a division by zero.

    Returns:
        A scalar tensor.

    Examples:
        >>> import torch
        >>> cv_squared(torch.tensor([1.0, 1.0, 1.0]))
        tensor(0.)
        >>> round(cv_squared(torch.tensor([0.0, 2.0])).item(), 4)
        1.0
    """
    if x.numel() <= 1:
        return x.new_zeros(())
    x = x.float()
    return x.var(correction=0) / (x.mean() ** 2 + eps)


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
    with torch.no_grad():  # grad mode is thread-local: a worker starts with it on
        for expert in experts:
            start, stop = bounds[expert], bounds[expert + 1]
            if stop > start:
                torch.index_select(x, 0, token_of_row[start:stop], out=rows[start:stop])
                torch.mm(rows[start:stop], weight[expert], out=out[start:stop])


def _experts_on_threads(x: torch.Tensor, token_of_row: torch.Tensor, weight: torch.Tensor,
                        counts: Sequence[int], rows: torch.Tensor, out: torch.Tensor, threads: int) -> None:
    """``out[block e] = x[token_of_row[block e]] @ weight[e]`` for every expert, on ``threads`` threads."""
    bounds = [0]
    for count in counts:
        bounds.append(bounds[-1] + count)
    groups, first = [], 0
    for t in range(1, threads + 1):  # contiguous shares of the experts, cut nearest to equal rows
        target = bounds[-1] * t / threads
        last = first
        while last < len(counts) and (t == threads or abs(bounds[last + 1] - target) <= abs(bounds[last] - target)):
            last += 1
        groups.append(range(first, last))
        first = last
    workers = _expert_workers(threads - 1)
    futures: list[Future] = [
        workers.submit(_gather_and_multiply, x, token_of_row, weight, bounds, group, rows, out)
        for group in groups[1:] if len(group)
    ]
    torch.set_num_threads(1)
    try:
        _gather_and_multiply(x, token_of_row, weight, bounds, groups[0], rows, out)
    finally:
        torch.set_num_threads(threads)
        for future in futures:  # every worker is done with the buffers before they are read or reused
            future.exception()
    for future in futures:
        future.result()


class SparseMoE(nn.Module):
    """Noisy top-k gated mixture of affine experts, evaluating only the selected experts.

    For a token ``x`` (a row of the input) the layer computes, as in paper Sec. "Mixture of
    Experts" (Shazeer et al. 2017)::

        H(x)  = x @ w_gate + eps * act(x @ w_noise),   eps ~ N(0, 1)   (training only)
        G(x)  = softmax(KeepTopK(H(x), top_k))          (zero outside the top k)
        y     = sum_i G(x)_i * (x @ weight[i] + bias[i])

    with ``act = softplus`` (Shazeer's reference) or ``softmax`` over the experts (the
    equation as printed in the paper). In eval mode ``eps = 0`` unless a noise sample is
    passed explicitly.

    ``.eval()``, not TorchRL's exploration type, turns the routing noise off: evaluate a
    policy with ``policy.eval()`` (as :func:`~parkour_torchrl.eval.evaluate_locomotion`
    does) and ``set_exploration_type(ExplorationType.DETERMINISTIC)`` for the action. The
    layer cannot follow the exploration type because TorchRL runs every loss's forward
    under ``DETERMINISTIC`` (``LossModule.deterministic_sampling_mode``), where the
    training noise must stay (the DAgger student's gates are trained with it); under
    ``DETERMINISTIC`` in training mode the routing is therefore still random. The auxiliary loss is
    ``importance_weight * cv_squared(Importance) + load_weight * cv_squared(Load)``
    where ``Importance = sum over the batch of G(x)`` and ``Load`` is Shazeer's smooth
    estimate of the number of tokens per expert (differentiable only while noise is
    applied; otherwise the hard token count, which carries no gradient). The batch is
    every leading dimension of the input, flattened.

    State-dict layout (all float parameters)::

        w_gate  (in_features, num_experts)    zero-initialised
        w_noise (in_features, num_experts)    zero-initialised
        weight  (num_experts, in_features, out_features)   x @ weight[i] is expert i
        bias    (num_experts, out_features)

    Experts are initialised like ``nn.Linear`` (uniform in +-1/sqrt(in_features)).

    Dispatch: the (token, selected expert) pairs are grouped by expert (a counting
    sort, stable: tokens keep their order within a group), their input rows gathered
    once, each expert runs one matmul on its contiguous block, and the gate-weighted
    sum per token, biases included, is one ``embedding_bag`` over the expert outputs.
    A single token takes a fast path that
    reads its k experts' weights as views. Only the top-k experts' matmuls run; an
    expert that receives no token costs nothing and gets no gradient. The block
    sizes are read on the host (``tolist``): one device synchronisation per call on
    CUDA. Without autograd on CPU, the gathered rows and the expert outputs live in
    two buffers kept between calls
    (``2 * tokens * top_k * features`` floats, 49 MB at batch 6000 for the paper's
    layer; :meth:`release_workspace` frees them), so a call is not thread-safe; and
    from 4096 (token, expert) pairs on, with more than one intra-op thread, each of
    ``torch.get_num_threads()`` threads gathers and multiplies a contiguous share of
    the experts single-threaded (helper threads shared by every layer of this
    process, rebuilt in a forked child) instead of one parallel kernel per expert.

    Noise replay: the routing noise ``eps`` is data, not state. Pass ``noise`` to use a
    given sample (in either mode); ask for ``return_noise=True`` to get the sample that
    was used (zeros when none was applied). Feeding the returned sample back with the
    same input and parameters reproduces the gates and output exactly, which is what a
    PPO update needs to recompute the log-probabilities of collection. The last sample
    is also kept in ``self.last_noise`` (``None`` when no noise was applied) for
    inspection; do not rely on it across calls.

    In a TensorDict pipeline use :class:`SparseMoEModule` (configurable keys; the aux loss
    broadcast to the batch shape, where TorchRL's losses and modules expect entries).

    Compilation and batching transforms (torch 2.13, CPU; ``tests/modules/test_moe_module.py``):

    - ``torch.compile`` (inductor, default ``fullgraph=False``) works in eval and training
      mode; a new batch size recompiles.
    - ``fullgraph=True`` fails: the dispatch reads the block sizes on the host
      (``tolist``), a data-dependent graph break by design. It stays: the sizes give one
      exact-size matmul per expert, with no padding to a capacity (the top-k FLOPs only),
      which is what makes the layer sparse; a dispatch without it (fixed capacity, or
      every expert) runs up to ``num_experts / top_k`` times the FLOPs, as
      :func:`dense_moe_reference` does.
    - ``torch.vmap`` and ``torch.func.stack_module_state`` ensembles fail (vmap cannot
      batch the dispatch's in-place ``scatter_``, and the block sizes are data). For an
      ensemble, loop over the members, or vmap :func:`dense_moe_reference` (same values,
      dense FLOPs) through ``torch.func.functional_call`` on a module that calls it.
    - TorchScript is not supported (data-dependent Python control flow and optional
      return arity).

    Args:
        in_features: width of the input.
        out_features: width of the output of every expert.
        num_experts: number of experts ``n``.
        top_k: number of experts evaluated per token, ``1 <= top_k <= num_experts``.
        noisy_gating: add the learned Gaussian routing noise in training mode.
        noise_activation: ``"softplus"`` (Shazeer) or ``"softmax"`` (the paper's
            printed equation).
        importance_weight: weight of the importance CV^2 loss (paper: 0.1).
        load_weight: weight of Shazeer's load CV^2 loss (paper: 0, unused).
        noise_epsilon: added to the noise std; 0 (default) keeps the formula above
            literally, Shazeer's reference uses 1e-2.

    Examples:
        >>> import torch
        >>> moe = SparseMoE(8, 6, num_experts=4, top_k=2)
        >>> x = torch.randn(5, 3, 8)
        >>> y, gates, aux_loss = moe(x)
        >>> y.shape, gates.shape, aux_loss.shape
        (torch.Size([5, 3, 6]), torch.Size([5, 3, 4]), torch.Size([]))
        >>> bool(((gates > 0).sum(-1) == 2).all())
        True
        >>> y1, g1, _, noise = moe(x, return_noise=True)  # training mode: noise drawn
        >>> y2, g2, _ = moe(x, noise=noise)  # replayed: identical
        >>> torch.equal(y1, y2) and torch.equal(g1, g2)
        True
        >>> _ = moe.eval(); moe(x)[0].shape
        torch.Size([5, 3, 6])
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        num_experts: int = 16,
        top_k: int = 4,
        noisy_gating: bool = True,
        noise_activation: str = "softplus",
        importance_weight: float = 0.1,
        load_weight: float = 0.0,
        noise_epsilon: float = 0.0,
    ) -> None:
        super().__init__()
        for name, value in (("in_features", in_features), ("out_features", out_features)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if int(num_experts) != num_experts or num_experts < 1:
            raise ValueError(f"num_experts must be a positive integer, got {num_experts!r}")
        if int(top_k) != top_k or not 1 <= top_k <= num_experts:
            raise ValueError(
                f"top_k must be an integer in [1, num_experts={num_experts}], got top_k={top_k!r}"
            )
        if noise_activation not in _NOISE_ACTIVATIONS:
            raise ValueError(
                f"noise_activation must be one of {_NOISE_ACTIVATIONS}, got {noise_activation!r}"
            )
        for name, value in (
            ("importance_weight", importance_weight),
            ("load_weight", load_weight),
            ("noise_epsilon", noise_epsilon),
        ):
            if value < 0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        self.in_features = int(in_features)
        self.out_features = int(out_features)
        self.num_experts = int(num_experts)
        self.top_k = int(top_k)
        self.noisy_gating = bool(noisy_gating)
        self.noise_activation = noise_activation
        self.importance_weight = float(importance_weight)
        self.load_weight = float(load_weight)
        self.noise_epsilon = float(noise_epsilon)
        self.w_gate = nn.Parameter(torch.zeros(in_features, num_experts))
        self.w_noise = nn.Parameter(torch.zeros(in_features, num_experts))
        self.weight = nn.Parameter(torch.empty(num_experts, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(num_experts, out_features))
        self.last_noise: torch.Tensor | None = None
        self._workspaces: dict[str, torch.Tensor] = {}
        self.reset_expert_parameters()

    def reset_expert_parameters(self) -> None:
        """Re-initialise the experts like ``nn.Linear`` and the gating matrices to zero."""
        bound = self.in_features**-0.5
        with torch.no_grad():
            self.weight.uniform_(-bound, bound)
            self.bias.uniform_(-bound, bound)
            self.w_gate.zero_()
            self.w_noise.zero_()

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, out_features={self.out_features}, "
            f"num_experts={self.num_experts}, top_k={self.top_k}, "
            f"noisy_gating={self.noisy_gating}, noise_activation={self.noise_activation!r}, "
            f"importance_weight={self.importance_weight}, load_weight={self.load_weight}"
        )

    @property
    def active_parameters(self) -> int:
        """Parameters used for one token: the gating matrices and ``top_k`` experts."""
        per_expert = self.in_features * self.out_features + self.out_features
        return self.w_gate.numel() + self.w_noise.numel() + self.top_k * per_expert

    # ------------------------------------------------------------------ gating
    def _noise_std(self, x: torch.Tensor) -> torch.Tensor:
        raw = x @ self.w_noise
        if self.noise_activation == "softplus":
            std = F.softplus(raw)
        else:
            std = torch.softmax(raw, dim=-1)
        if self.noise_epsilon:
            std = std + self.noise_epsilon
        return std

    def route(
        self, x: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Gating only, on a 2-D input ``(tokens, in_features)``.

        Args:
            x: input rows.
            noise: routing noise ``eps`` of shape ``(tokens, num_experts)``, or None to
                draw it (training mode) or apply none (eval mode).

        Returns:
            ``(top_gates, top_experts, aux_loss, noise)``: the softmax weights of the
            selected experts ``(tokens, top_k)``, their indices ``(tokens, top_k)``
            (int64), the auxiliary loss (scalar) and the noise that was applied (or
            None).
        """
        clean_logits = x @ self.w_gate
        apply_noise = self.noisy_gating and (noise is not None or self.training)
        if apply_noise:
            noise_std = self._noise_std(x)
            if noise is None:
                noise = torch.randn_like(clean_logits)
            logits = clean_logits + noise * noise_std
        else:
            noise = None
            logits = clean_logits
        want_load = self.load_weight > 0
        # The load estimator needs the (k+1)-th largest logit as the threshold.
        num_top = self.top_k + 1 if (want_load and apply_noise and self.top_k < self.num_experts) else self.top_k
        top_logits, top_experts = logits.topk(num_top, dim=-1, sorted=True)
        # topk returns descending values, so column 0 is the row max: a hand-written
        # softmax over k columns is ~4x faster than torch.softmax on CPU for k=4
        # (measured; the generic kernel is tuned for long rows).
        kept = top_logits[:, : self.top_k]
        top_gates = (kept - kept[:, :1].detach()).exp()
        top_gates = top_gates / top_gates.sum(-1, keepdim=True)
        top_experts_k = top_experts[:, : self.top_k]

        aux_loss = clean_logits.new_zeros(())
        if self.importance_weight > 0 or want_load:
            importance = clean_logits.new_zeros(self.num_experts).index_add(
                0, top_experts_k.reshape(-1), top_gates.reshape(-1)
            )
            if self.importance_weight > 0:
                aux_loss = aux_loss + self.importance_weight * cv_squared(importance)
            if want_load:
                if apply_noise and self.top_k < self.num_experts:
                    load = self._smooth_load(clean_logits, logits, noise_std, top_logits)
                else:
                    load = torch.bincount(
                        top_experts_k.reshape(-1), minlength=self.num_experts
                    ).to(clean_logits.dtype)
                aux_loss = aux_loss + self.load_weight * cv_squared(load)
        return top_gates, top_experts_k, aux_loss, noise

    def _smooth_load(
        self,
        clean_logits: torch.Tensor,
        noisy_logits: torch.Tensor,
        noise_std: torch.Tensor,
        top_logits: torch.Tensor,
    ) -> torch.Tensor:
        # Shazeer's estimator: P(expert i stays in the top k when only its own noise is
        # redrawn) = Phi((clean_i - threshold) / std_i), where the threshold is the k-th
        # largest noisy logit of the other experts.
        threshold_if_in = top_logits[:, self.top_k : self.top_k + 1]
        threshold_if_out = top_logits[:, self.top_k - 1 : self.top_k]
        is_in = noisy_logits > threshold_if_in
        std = noise_std.clamp_min(1e-9)
        prob_if_in = torch.special.ndtr((clean_logits - threshold_if_in) / std)
        prob_if_out = torch.special.ndtr((clean_logits - threshold_if_out) / std)
        return torch.where(is_in, prob_if_in, prob_if_out).sum(0)

    # ---------------------------------------------------------------- dispatch
    def _workspace(self, name: str, rows: int, cols: int, like: torch.Tensor) -> torch.Tensor:
        # Why: on CPU a fresh (tokens * top_k, features) temporary is a fresh mmap'd
        # block (glibc returns large blocks to the OS on free), and first-touch page
        # faults cost more than the gather itself (profiled: 2x on the layer at batch
        # 6000). CUDA's caching allocator already reuses memory, so this is CPU only,
        # without autograd only. Not thread-safe: one module, one caller at a time.
        needed = rows * cols
        buffer = self._workspaces.get(name)
        if buffer is None or buffer.numel() < needed or buffer.dtype != like.dtype or buffer.device != like.device:
            with torch.inference_mode(False):  # a normal tensor: usable in and outside inference mode
                buffer = torch.empty(needed, dtype=like.dtype, device=like.device)
            self._workspaces[name] = buffer
        return buffer[:needed].view(rows, cols)

    def release_workspace(self) -> None:
        """Free the CPU inference buffers kept between calls (they regrow on demand)."""
        self._workspaces.clear()

    def _experts_single(
        self, x: torch.Tensor, top_gates: torch.Tensor, top_experts: torch.Tensor
    ) -> torch.Tensor:
        # One token: the k experts' weights are views (no copy), k small matmuls.
        y = None
        for slot, expert in enumerate(top_experts[0].tolist()):
            contrib = torch.addmm(self.bias[expert : expert + 1], x, self.weight[expert])
            contrib = contrib * top_gates[:, slot : slot + 1]
            y = contrib if y is None else y + contrib
        return y

    def _dispatch_plan(self, top_experts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        """Where each (token, slot) pair goes when the pairs are grouped by expert.

        Returns ``(position, token_of_row, counts)``: ``position[t, j]`` is the row of
        pair ``(t, j)`` in the expert-grouped layout, ``token_of_row[r]`` the token
        whose input fills row ``r``, ``counts[e]`` the block size of expert ``e``.
        Within a block tokens keep their order, as a stable sort by expert would give
        (so the sums are deterministic).
        """
        # Why not ``sort``: with 16 experts a counting sort (a running count per expert
        # over a (experts, tokens) mask) is 2x cheaper than the comparison sort of the
        # flattened pairs on CPU, and yields both index maps without a scatter of the
        # sort's permutation (measured at batch 6000: 0.7 ms against 1.4 ms).
        num_tokens, k = top_experts.shape
        index_dtype = torch.int32 if num_tokens * k < 2**31 else torch.int64
        selected = top_experts.new_zeros(self.num_experts, num_tokens, dtype=index_dtype)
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

    def _experts_dispatch(
        self,
        x: torch.Tensor,
        top_gates: torch.Tensor,
        top_experts: torch.Tensor,
    ) -> torch.Tensor:
        num_tokens, k = top_experts.shape
        num_pairs = num_tokens * k
        position, token_of_row, counts = self._dispatch_plan(top_experts)
        # Whole-batch kernels rather than per-expert ones: every parallel kernel ends in
        # a thread barrier, and on a CPU shared with other processes each barrier can
        # cost a scheduler time slice (measured there: 3x slower with per-expert
        # gathers, equal on an idle core).
        # The experts' biases ride along as num_experts extra rows after the expert
        # outputs, so the combine below adds sum_j G_j b_j in the same pass instead of
        # a separate (tokens, experts) @ (experts, features) matmul over the output.
        use_workspace = not torch.is_grad_enabled() and x.device.type == "cpu"
        if use_workspace:
            rows = self._workspace("rows", num_pairs, self.in_features, x)
            expert_out = self._workspace("expert_out", num_pairs + self.num_experts, self.out_features, x)
            threads = torch.get_num_threads()
            if threads > 1 and num_pairs >= _MIN_THREADED_PAIRS:
                _experts_on_threads(x, token_of_row, self.weight, counts, rows, expert_out, threads)
            else:
                torch.index_select(x, 0, token_of_row, out=rows)
                start = 0
                for expert, count in enumerate(counts):
                    if count:
                        stop = start + count
                        torch.mm(rows[start:stop], self.weight[expert], out=expert_out[start:stop])
                        start = stop
            expert_out[num_pairs:].copy_(self.bias)
        else:
            rows = x.index_select(0, token_of_row)
            # split and unbind, not a slice and an index per expert: the backward of
            # each ``weight[e]`` and ``rows[a:b]`` fills a zero tensor of the whole
            # parameter (input) and adds it up, 16 of each per call; split and unbind
            # put the pieces together once. Measured in the teacher's PPO update
            # (768 tokens, 16 experts of 256 x 256): those fills and adds were 17% of
            # its time. The gradients are the same numbers.
            blocks = [
                block @ weight
                for block, weight, count in zip(rows.split(counts), self.weight.unbind(0), counts)
                if count
            ]
            blocks.append(self.bias.to(rows.dtype))
            expert_out = torch.cat(blocks)
        # Combine: y[t] = sum_j G[t, j] * (expert_out[position of (t, j)] + b[e_tj]),
        # exactly embedding_bag(sum, per_sample_weights): one pass that fuses the gate
        # scaling, the gather and the sum, without the atomics of a scatter-add
        # (measured 2x faster than mul_ + index_add_ on CPU).
        bags = torch.cat((position, top_experts + num_pairs), dim=1)
        return F.embedding_bag(bags, expert_out, per_sample_weights=top_gates.repeat(1, 2), mode="sum")

    def forward(
        self,
        x: torch.Tensor,
        noise: torch.Tensor | None = None,
        return_noise: bool = False,
    ) -> tuple[torch.Tensor, ...]:
        """Mix the top-k experts of every row of ``x``.

        Args:
            x: input of shape ``(..., in_features)``; any leading dims.
            noise: routing noise ``eps`` of shape ``(..., num_experts)`` to use instead
                of drawing one; requires ``noisy_gating``.
            return_noise: also return the noise that was applied (zeros when none).

        Returns:
            ``(y, gates, aux_loss)`` or, with ``return_noise``, ``(y, gates, aux_loss,
            noise)``: ``y`` is ``(..., out_features)``, ``gates`` the dense gate matrix
            ``(..., num_experts)`` with exactly ``top_k`` non-zeros per row summing to
            one, ``aux_loss`` a scalar over the whole batch.
        """
        if x.shape[-1] != self.in_features:
            raise ValueError(
                f"input width {x.shape[-1]} does not match in_features={self.in_features} "
                f"(input shape {tuple(x.shape)})"
            )
        lead_shape = x.shape[:-1]
        x2 = x.reshape(-1, self.in_features)
        noise2 = None
        if noise is not None:
            if not self.noisy_gating:
                raise ValueError("noise was given but noisy_gating=False; pass noise=None")
            if noise.shape != (*lead_shape, self.num_experts):
                raise ValueError(
                    f"noise shape {tuple(noise.shape)} must be the input's leading shape "
                    f"plus num_experts: {(*lead_shape, self.num_experts)}"
                )
            noise2 = noise.reshape(-1, self.num_experts).to(x2.dtype)
        top_gates, top_experts, aux_loss, used_noise = self.route(x2, noise2)
        gates = x2.new_zeros(x2.shape[0], self.num_experts).scatter(1, top_experts, top_gates)
        if x2.shape[0] == 1:
            y = self._experts_single(x2, top_gates, top_experts)
        elif x2.shape[0] == 0:
            y = x2.new_zeros(0, self.out_features)
        else:
            y = self._experts_dispatch(x2, top_gates, top_experts)
        y = y.reshape(*lead_shape, self.out_features)
        gates = gates.reshape(*lead_shape, self.num_experts)
        self.last_noise = None if used_noise is None else used_noise.reshape(*lead_shape, self.num_experts)
        if return_noise:
            noise_out = self.last_noise if self.last_noise is not None else torch.zeros_like(gates)
            return y, gates, aux_loss, noise_out
        return y, gates, aux_loss


def dense_moe_reference(
    moe: SparseMoE, x: torch.Tensor, noise: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Evaluate every expert and mask by the gates: the slow, obviously correct MoE.

    Used to check :class:`SparseMoE`'s dispatch (values and gradients); runs
    ``num_experts / top_k`` times the FLOPs.

    Args:
        moe: the layer whose parameters and gating to use.
        x: input ``(..., in_features)``.
        noise: optional routing noise, as for :meth:`SparseMoE.forward`.

    Returns:
        ``(y, gates, aux_loss)`` like :meth:`SparseMoE.forward`.

    Examples:
        >>> import torch
        >>> moe = SparseMoE(8, 6, num_experts=4, top_k=2).eval()
        >>> x = torch.randn(7, 8)
        >>> torch.allclose(dense_moe_reference(moe, x)[0], moe(x)[0], atol=1e-6)
        True
    """
    lead_shape = x.shape[:-1]
    x2 = x.reshape(-1, moe.in_features)
    noise2 = None if noise is None else noise.reshape(-1, moe.num_experts)
    top_gates, top_experts, aux_loss, _ = moe.route(x2, noise2)
    gates = x2.new_zeros(x2.shape[0], moe.num_experts).scatter(1, top_experts, top_gates)
    all_experts = torch.einsum("ti,eio->teo", x2, moe.weight) + moe.bias
    y = (gates.unsqueeze(-1) * all_experts).sum(1)
    return (
        y.reshape(*lead_shape, moe.out_features),
        gates.reshape(*lead_shape, moe.num_experts),
        aux_loss,
    )


class SparseMoEModule(TensorDictModuleBase):
    """A :class:`SparseMoE` layer as a TensorDict module: configurable keys, composable aux losses.

    Reads ``in_keys`` (concatenated along the last dim, in order) and writes four entries:

    - ``out_keys[0]``: the mixture's output ``(*batch, out_features)``;
    - the gates ``(*batch, num_experts)`` (``out_keys[1]``, default ``(prefix, "gates")``);
    - the auxiliary (load-balancing) loss of this call (``out_keys[2]``, default
      ``(prefix, "aux_loss")``): one scalar over the whole batch, broadcast to the
      input's batch shape so that it fits the tensordict; ``.mean()`` recovers the
      scalar and its gradient;
    - the routing noise actually used (``out_keys[3]``, default ``(prefix, "noise")``):
      N(0, 1) draws in training mode, zeros in eval mode (``.eval()`` is what turns the
      noise off, not the exploration type: see :class:`SparseMoE`).

    The module declares its loss under the name ``f"{prefix}_aux"`` and its noise as a
    replay entry (``aux_loss_keys``, ``replay_keys``: the interface of
    :mod:`parkour_torchrl.modules.auxiliary`), so that several layers in one
    ``TensorDictSequential`` with different prefixes keep their losses apart
    (``loss_<prefix>_aux`` in :class:`~parkour_torchrl.objectives.MoEPPOLoss`) or sum
    them (:func:`~parkour_torchrl.modules.auxiliary.total_aux_loss`). Two layers with
    the same prefix would overwrite each other's entries: that is refused when the
    losses read the declarations.

    With ``replay_noise`` set (:func:`~parkour_torchrl.modules.auxiliary.replay_recorded_noise`,
    as the PPO losses do) the module reads its noise entry back instead of drawing, so a
    recomputation reproduces the gates of collection exactly.

    Args:
        moe: the layer (its widths, experts, top k and loss weights).
        in_keys: entries read and concatenated along the last dim.
        out_keys: the output key, optionally followed by the gates, aux-loss and noise keys.

    Keyword Args:
        prefix: the root of the default gate, aux-loss and noise keys and the loss name.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> seq = TensorDictSequential(
        ...     SparseMoEModule(SparseMoE(16, 16, 8, 2), in_keys=["h"], out_keys=["h1"], prefix="moe1"),
        ...     SparseMoEModule(SparseMoE(16, 4, 8, 2), in_keys=["h1"], out_keys=["y"], prefix="moe2"),
        ... )
        >>> td = seq(TensorDict(h=torch.randn(5, 3, 16), batch_size=[5, 3]))
        >>> td["y"].shape, td["moe1", "gates"].shape, td["moe2", "aux_loss"].shape
        (torch.Size([5, 3, 4]), torch.Size([5, 3, 8]), torch.Size([5, 3]))
        >>> from parkour_torchrl.modules.auxiliary import aux_loss_keys
        >>> aux_loss_keys(seq)
        {'moe1_aux': ('moe1', 'aux_loss'), 'moe2_aux': ('moe2', 'aux_loss')}
    """

    def __init__(
        self,
        moe: SparseMoE,
        in_keys: Sequence[NestedKey],
        out_keys: Sequence[NestedKey],
        *,
        prefix: str = "moe",
    ) -> None:
        super().__init__()
        if not isinstance(moe, SparseMoE):
            raise TypeError(f"moe must be a SparseMoE, got {type(moe).__name__}")
        if not isinstance(prefix, str) or not prefix:
            raise ValueError(f"prefix must be a non-empty string, got {prefix!r}")
        in_keys, out_keys = list(in_keys), list(out_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one key")
        if not 1 <= len(out_keys) <= 4:
            raise ValueError(f"out_keys must be 1 to 4 keys (output, gates, aux loss, noise), got {out_keys}")
        defaults = [None, (prefix, "gates"), (prefix, "aux_loss"), (prefix, "noise")]
        out_keys = out_keys + defaults[len(out_keys):]
        self.moe = moe
        self.prefix = prefix
        self.in_keys = in_keys
        self.out_keys = out_keys
        self.replay_noise = False
        self.aux_loss_keys: dict[str, NestedKey] = {f"{prefix}_aux": out_keys[2]}
        self.replay_keys: list[NestedKey] = [out_keys[3]]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pieces = [tensordict.get(key) for key in self.in_keys]
        x = pieces[0] if len(pieces) == 1 else torch.cat(pieces, dim=-1)
        out_key, gates_key, aux_key, noise_key = self.out_keys
        noise = None
        if self.replay_noise:
            noise = tensordict.get(noise_key, None)
            if noise is None:
                raise ValueError(f"replay_noise is on but the input has no {noise_key!r} entry to replay")
            if not self.moe.noisy_gating:
                noise = None
        y, gates, aux_loss, used_noise = self.moe(x, noise=noise, return_noise=True)
        tensordict.set(out_key, y)
        tensordict.set(gates_key, gates)
        tensordict.set(aux_key, aux_loss.expand(x.shape[:-1]))
        tensordict.set(noise_key, used_noise)
        return tensordict
