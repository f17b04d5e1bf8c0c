"""Sparsely gated mixture of experts (Shazeer et al. 2017) with real conditional compute.

The layer of the paper's actor: noisy top-k gating over ``num_experts`` affine experts,
of which only the ``top_k`` selected per token are evaluated.

Why this is hand-written: neither torch nor TorchRL ships a sparse MoE layer. torch
has a grouped matmul (``torch.nn.functional.grouped_mm``), but it targets bf16 on CUDA:
on CPU float32 it runs the same per-group matmuls (timed equal to the loop here), its
``torch.compile`` path accepts bf16 only, and it needs 16-byte aligned strides. The
dispatch here is "sort tokens by expert, then one dense matmul per expert", which runs
for any shape, dtype and device.

This module is the layer and its gating; the dispatch (and its CPU threads) is
:mod:`parkour_torchrl.modules.moe_dispatch`, the TensorDict module
:mod:`parkour_torchrl.modules.moe_module`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from parkour_torchrl.modules.moe_dispatch import ExpertWorkspace, experts_dispatch, experts_single

__all__ = ["SparseMoE", "cv_squared", "dense_moe_reference"]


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

    Dispatch (:mod:`~parkour_torchrl.modules.moe_dispatch`): the (token, selected expert)
    pairs are grouped by expert (a counting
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

    In a TensorDict pipeline use :class:`~parkour_torchrl.modules.SparseMoEModule` (configurable keys; the aux loss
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
        self._workspace = ExpertWorkspace()  # CPU inference buffers (moe_dispatch)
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
    def release_workspace(self) -> None:
        """Free the CPU inference buffers kept between calls (they regrow on demand)."""
        self._workspace.clear()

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
            y = experts_single(x2, self.weight, self.bias, top_gates, top_experts)
        elif x2.shape[0] == 0:
            y = x2.new_zeros(0, self.out_features)
        else:
            y = experts_dispatch(x2, self.weight, self.bias, top_gates, top_experts, self._workspace)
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
