"""Expert analysis of a sparse MoE: utilisation, gate time series and gradient attribution.

The paper analyses its MoE actor in three ways (Sec. IV, Fig. 4): how often each expert
is used ("used in just 7.7% of timesteps ... other experts from 17% to 41%"), each
expert's gate value along a trial with its cyclical pattern (Fig. 4a), and which parts
of the observation each expert's gate is sensitive to (Fig. 4b: "for each expert
non-zero gradients are collected across timesteps and the average absolute gradient for
each component of the observation is taken"). The functions here compute the same for
any module that holds a :class:`~parkour_torchrl.modules.SparseMoE` (or the layer
itself), by forward hooks on the layer rather than by any tensordict key:

* :class:`GateRecorder` captures every call's gates and layer input (and the input of
  the module it hooks, e.g. the 591-wide actor input of a ``MoEActorNet``);
* :func:`~parkour_torchrl.eval.expert_rollout.record_rollout` runs a policy on a
  :class:`~parkour_torchrl.envs.ParkourEnv`
  and records per step the gates, the MoE's input, the actor input, the raw foot
  contacts (from the simulator's contact sensors, not the noised/flipped observation),
  the base and foot positions and each env's terrain type;
* :func:`utilisation_report`, :func:`gate_attribution` and :func:`gate_periodicity`
  reduce what was recorded; :mod:`.expert_reports` draws it (matplotlib, Agg:
  ``plot_utilisation``, ``plot_gate_series``, ``plot_attribution``) and prints it
  (``utilisation_markdown``, ``periodicity_markdown``, ``attribution_markdown``).

What "gate" means in the attribution (``targets``):

* ``"gate"``: the layer's gate ``G(x)_i``, the softmax over the top-k logits, zero
  outside them (paper eq. 4). For an expert outside the top-k the gate is 0 in a
  neighbourhood of the input, so its gradient is exactly zero: as the paper says, only
  the tokens that select the expert are averaged ("non-zero gradients are collected").
  An expert that no token selects has no attribution (NaN).
* ``"prob"``: the clean router's softmax over all experts, ``softmax(x @ w_gate)_i``
  (no top-k, no noise), defined and differentiable for every token, averaged over all
  tokens: what pulls the router towards or away from an expert, whether or not it is
  selected.
* ``"logit"``: the clean router logit ``(x @ w_gate)_i``, averaged over all tokens.

``recipes/analyze_experts.py`` plots ``"gate"``, the paper's quantity, beside ``"prob"``:
the gate's gradient mixes the router's preference with the competition among the k
selected experts (it is zero wherever the expert is out), the probability's is the
router's alone and is averaged over the same tokens for every expert, so a rarely
selected expert is not judged on a few tokens. Both are gradients through the whole
network before the MoE (in a ``MoEActorNet`` the layer sees ``pre(x)``), with respect
to the network's input.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from torch import nn

from parkour_torchrl import layout
from parkour_torchrl._attributes import eval_mode, set_attribute
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.input_grad import InputColumnsGradLinear
from parkour_torchrl.modules.moe import SparseMoE
from parkour_torchrl.utils.metrics import expert_utilisation

__all__ = [
    "actor_input_components",
    "attribution_by_component",
    "ATTRIBUTION_TARGETS",
    "autocorrelation",
    "find_sparse_moe",
    "gate_attribution",
    "gate_periodicity",
    "GateRecorder",
    "utilisation_report",
]

#: What :func:`gate_attribution` can differentiate (see the module docstring).
ATTRIBUTION_TARGETS: tuple[str, ...] = ("gate", "prob", "logit")


def find_sparse_moe(module: nn.Module, layer: str | None = None) -> tuple[str, SparseMoE]:
    """The :class:`SparseMoE` inside ``module`` (or ``module`` itself), with its name.

    Args:
        module: a SparseMoE or any module containing one (``MoEActorNet``, a ``MoEActor``,
            a teacher's policy).
        layer: the submodule name when ``module`` holds several MoE layers.

    Raises:
        ConfigError: no SparseMoE inside ``module``, ``layer`` names none, or several
            are inside and ``layer`` is not given.

    Examples:
        >>> from parkour_torchrl.modules import make_actor_net
        >>> name, moe = find_sparse_moe(make_actor_net("moe"))
        >>> name, moe.num_experts
        ('moe', 16)
        >>> find_sparse_moe(make_actor_net("mlp_small"))
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: MLP holds no SparseMoE: the expert analysis needs a MoE actor (model=moe)
    """
    layers = {name: m for name, m in module.named_modules() if isinstance(m, SparseMoE)}
    if not layers:
        raise ConfigError(
            f"{type(module).__name__} holds no SparseMoE: the expert analysis needs a MoE actor (model=moe)")
    if layer is not None:
        if layer not in layers:
            raise ConfigError(f"layer must be one of {sorted(layers)}, got {layer!r}")
        return layer, layers[layer]
    if len(layers) > 1:
        raise ConfigError(
            f"{type(module).__name__} holds {len(layers)} SparseMoE layers; pass layer= one of {sorted(layers)}")
    return next(iter(layers.items()))


class GateRecorder(contextlib.AbstractContextManager):
    """Forward hooks that keep what a :class:`SparseMoE` saw and chose, call by call.

    Within the ``with`` block every forward of the layer appends its gates ``(..., n)``
    and, with ``keep_inputs``, its input ``(..., in_features)``; a tensor first
    argument of ``module`` itself (the 591-wide actor input of a ``MoEActorNet``) is
    kept too. Everything is detached: the recorder does not change gradients.

    Args:
        module: a SparseMoE or a module holding one (:func:`find_sparse_moe`).
        layer: which layer, when ``module`` holds several.
        keep_inputs: also keep the layer's and the module's inputs.

    Attributes:
        moe: the hooked layer.
        gates, moe_inputs, inputs: lists with one tensor per call.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules import make_actor_net
        >>> net = make_actor_net("moe").eval()
        >>> with GateRecorder(net) as rec:
        ...     _ = net(torch.randn(5, 591))
        >>> rec.gates[0].shape, rec.moe_inputs[0].shape, rec.inputs[0].shape
        (torch.Size([5, 16]), torch.Size([5, 256]), torch.Size([5, 591]))
    """

    def __init__(self, module: nn.Module, layer: str | None = None, keep_inputs: bool = True) -> None:
        self.module = module
        self.layer_name, self.moe = find_sparse_moe(module, layer)
        self.keep_inputs = keep_inputs
        self.gates: list[torch.Tensor] = []
        self.moe_inputs: list[torch.Tensor] = []
        self.inputs: list[torch.Tensor] = []
        self._handles: list[Any] = []

    def _on_moe(self, _module: nn.Module, args: tuple, output: tuple) -> None:
        self.gates.append(output[1].detach())
        if self.keep_inputs:
            self.moe_inputs.append(args[0].detach())

    def _on_module(self, _module: nn.Module, args: tuple) -> None:
        if self.keep_inputs and args and isinstance(args[0], torch.Tensor):
            self.inputs.append(args[0].detach())

    def __enter__(self) -> GateRecorder:
        self._handles = [self.moe.register_forward_hook(self._on_moe)]
        if self.module is not self.moe:
            self._handles.append(self.module.register_forward_pre_hook(self._on_module))
        return self

    def __exit__(self, *exc: Any) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles = []

    def clear(self) -> None:
        """Forget what was recorded (the hooks stay)."""
        self.gates.clear()
        self.moe_inputs.clear()
        self.inputs.clear()


# ------------------------------------------------------------------ utilisation
def _utilisation(gates: torch.Tensor, dead_fraction: float) -> dict[str, Any]:
    n = gates.shape[-1]
    tokens = gates.shape[0]
    rate = expert_utilisation(gates).double() if tokens else gates.new_zeros(n, dtype=torch.float64)
    share = rate / rate.sum() if tokens else rate
    importance = gates.double().sum(0)
    gate_share = importance / importance.sum() if tokens else importance
    nonzero = share[share > 0]
    entropy = float(-(nonzero * nonzero.log()).sum()) if tokens else 0.0

    def cv2(x: torch.Tensor) -> float:
        return float(x.var(correction=0) / (x.mean() ** 2 + 1e-10)) if tokens else 0.0

    return {
        "tokens": tokens,
        "selection_rate": rate.tolist(),
        "token_share": share.tolist(),
        "gate_share": gate_share.tolist(),
        "load_cv_squared": cv2(rate),
        "importance_cv_squared": cv2(importance),
        "effective_experts": math.exp(entropy),
        "nearly_dead": [i for i, s in enumerate(share.tolist()) if tokens and s < dead_fraction / n],
    }


def utilisation_report(
    gates: torch.Tensor, groups: Sequence[str] | None = None, *, dead_fraction: float = 0.1
) -> dict[str, Any]:
    """How the tokens are shared among the experts, overall and per group (e.g. terrain type).

    Args:
        gates: dense gates ``(..., n)`` of a :class:`SparseMoE` (``top_k`` non-zeros a row);
            every leading index is a token.
        groups: one label per token (the flattened leading dims), or None.
        dead_fraction: an expert is *nearly dead* when its token share is below
            ``dead_fraction / n`` (a tenth of the uniform share by default).

    Returns:
        ``{"overall": u, "by_group": {label: u}}`` (no ``by_group`` without ``groups``),
        each ``u`` holding: ``tokens``; per expert ``selection_rate`` (fraction of the
        tokens whose top-k holds the expert: the paper's "used in x% of timesteps", as
        :func:`parkour_torchrl.utils.metrics.expert_utilisation`; sums to k),
        ``token_share`` (the same divided by k: sums to 1, uniform ``1/n``) and
        ``gate_share`` (its share of the summed gate values, the importance of the
        balancing loss); ``load_cv_squared`` and ``importance_cv_squared`` (0 when
        balanced), ``effective_experts`` (``exp`` of the entropy of the token shares: n
        when balanced, k when always the same k) and ``nearly_dead`` (expert indices).

    Examples:
        >>> import torch
        >>> gates = torch.tensor([[0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0], [0, 0.5, 0.5, 0]])
        >>> u = utilisation_report(gates, ["flat", "flat", "box"])
        >>> [round(r, 3) for r in u["overall"]["selection_rate"]], u["overall"]["nearly_dead"]
        ([0.667, 1.0, 0.333, 0.0], [3])
        >>> u["by_group"]["box"]["token_share"]
        [0.0, 0.5, 0.5, 0.0]
    """
    if gates.dim() < 1:
        raise ConfigError(f"gates must have an expert dimension, got shape {tuple(gates.shape)}")
    flat = gates.detach().reshape(-1, gates.shape[-1]).cpu()
    result: dict[str, Any] = {"overall": _utilisation(flat, dead_fraction)}
    if groups is not None:
        groups = list(groups)
        if len(groups) != flat.shape[0]:
            raise ConfigError(f"groups must give one label per token ({flat.shape[0]}), got {len(groups)}")
        result["by_group"] = {}
        for label in dict.fromkeys(groups):
            index = torch.tensor([i for i, g in enumerate(groups) if g == label])
            result["by_group"][label] = _utilisation(flat[index], dead_fraction)
    return result


# ------------------------------------------------------------------ attribution
def actor_input_components() -> dict[str, slice]:
    """The components of the 591-wide actor input, in layout order (:data:`parkour_torchrl.layout.ACTOR_INPUT_LAYOUT`).

    Examples:
        >>> components = actor_input_components()
        >>> list(components)[:3], components["heading"]
        (['proprio', 'heading', 'perception_latent'], slice(48, 50, None))
    """
    return {name: layout.actor_input_slice(name) for name, _ in layout.ACTOR_INPUT_LAYOUT}


def gate_attribution(
    module: nn.Module,
    inputs: torch.Tensor,
    *,
    layer: str | None = None,
    targets: Sequence[str] = ("gate", "prob"),
    batch_size: int = 4096,
    forward: Callable[[torch.Tensor], Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Mean absolute gradient of each expert's gate with respect to each input column.

    ``module(inputs)`` is run in eval mode (no routing noise) with gradients on; a hook
    on the MoE layer takes its input ``h`` (for a ``MoEActorNet``, ``h = pre(x)``: the
    gradient goes through the layers before the MoE back to ``x``) and its gates, and
    for each expert ``i`` and each target (module docstring) ``d target_i / d x`` is
    taken per token. The rows of ``inputs`` must not interact in ``module`` (true of the
    MLPs and the MoE here), so one backward of the sum over the batch gives every
    token's own gradient. A first layer that limits its input gradient to some columns
    (the teacher's actor) computes it for all of them here.

    Args:
        module: a SparseMoE or a module holding one, called on ``inputs``.
        inputs: ``(tokens, width)``: e.g. the actor inputs recorded by
            :func:`~parkour_torchrl.eval.expert_rollout.record_rollout`.
        layer: which MoE layer, when ``module`` holds several.
        targets: any of :data:`ATTRIBUTION_TARGETS`.
        batch_size: tokens per forward/backward (memory).
        forward: call this instead of ``module`` (it must run ``module``'s MoE layer).
        progress: a tqdm bar over the batches.

    Returns:
        ``{target: {"per_column": (n, width) list, "tokens": per-expert token counts}}``
        plus ``"num_tokens"``: the mean over the counted tokens of ``|d target_i / d x_j|``;
        for ``"gate"`` the tokens that selected expert ``i`` (NaN where none did), for
        ``"prob"`` and ``"logit"`` all tokens. :func:`attribution_by_component` groups
        the columns.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules import SparseMoE
        >>> moe = SparseMoE(3, 2, num_experts=4, top_k=2)
        >>> with torch.no_grad():
        ...     _ = moe.w_gate.copy_(torch.tensor([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]]))
        >>> out = gate_attribution(moe, torch.randn(8, 3), targets=["logit"])
        >>> out["logit"]["per_column"][0]  # logit 0 is x[0]: gradient 1 on column 0
        [1.0, 0.0, 0.0]
    """
    from tqdm import tqdm

    unknown = [t for t in targets if t not in ATTRIBUTION_TARGETS]
    if unknown or not targets:
        raise ConfigError(f"targets must be a non-empty list of {ATTRIBUTION_TARGETS}, got {list(targets)}")
    if inputs.dim() != 2:
        raise ConfigError(f"inputs must be (tokens, width), got shape {tuple(inputs.shape)}")
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ConfigError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    _, moe = find_sparse_moe(module, layer)
    run = module if forward is None else forward
    n, width = moe.num_experts, inputs.shape[1]
    sums = {t: torch.zeros(n, width, dtype=torch.float64) for t in targets}
    counts = {t: torch.zeros(n, dtype=torch.float64) for t in targets}
    captured: dict[str, torch.Tensor] = {}

    def hook(_m: nn.Module, args: tuple, output: tuple) -> None:
        captured["h"], captured["gates"] = args[0], output[1]

    params = list(module.parameters())
    with contextlib.ExitStack() as stack:
        stack.enter_context(eval_mode(module))
        # the teacher's actor computes its input gradient only for the encoder latents
        # (modules/input_grad.py): the attribution needs it for every column
        layers = [m for m in module.modules() if isinstance(m, InputColumnsGradLinear)]
        stack.enter_context(set_attribute(layers, "grad_columns", slice(None)))
        stack.enter_context(torch.enable_grad())
        stack.enter_context(set_attribute(params, "requires_grad", False))  # gradients of x only
        handle = moe.register_forward_hook(hook)
        stack.callback(handle.remove)
        batches = range(0, inputs.shape[0], batch_size)
        for start in tqdm(batches, desc="attribution", disable=not progress, leave=False):
            x = inputs[start : start + batch_size].detach().clone().requires_grad_(True)
            captured.clear()
            run(x)
            if "h" not in captured:
                raise ConfigError(f"{type(module).__name__}'s forward did not run its SparseMoE layer")
            h, gates = captured["h"], captured["gates"].reshape(-1, n)
            logits = h.reshape(-1, moe.in_features) @ moe.w_gate
            values = {"gate": gates, "prob": torch.softmax(logits, -1), "logit": logits}
            selected = (gates > 0).detach().double().cpu()
            for t in targets:
                for expert in range(n):
                    (grad,) = torch.autograd.grad(values[t][:, expert].sum(), x, retain_graph=True,
                                                  allow_unused=True)
                    grad = torch.zeros_like(x) if grad is None else grad
                    grad = grad.detach().abs().double().cpu()
                    if t == "gate":
                        sums[t][expert] += selected[:, expert] @ grad
                        counts[t][expert] += selected[:, expert].sum()
                    else:
                        sums[t][expert] += grad.sum(0)
                        counts[t][expert] += grad.shape[0]
    out: dict[str, Any] = {"num_tokens": int(inputs.shape[0])}
    for t in targets:
        mean = sums[t] / counts[t][:, None]  # 0/0: an expert no token selected
        out[t] = {"per_column": mean.tolist(), "tokens": counts[t].long().tolist()}
    return out


def attribution_by_component(
    per_column: Sequence[Sequence[float]] | torch.Tensor, components: Mapping[str, slice] | None = None
) -> dict[str, list[float]]:
    """Mean over each component's columns of a ``(n, width)`` attribution: ``{component: [n values]}``.

    The mean, not the sum, so that the 480-wide history and the 2-wide heading compare
    per input; ``components`` defaults to the actor input's (:func:`actor_input_components`).

    Examples:
        >>> attribution_by_component([[1.0, 3.0, 0.0]], {"a": slice(0, 2), "b": slice(2, 3)})
        {'a': [2.0], 'b': [0.0]}
    """
    table = torch.as_tensor(per_column, dtype=torch.float64)
    components = actor_input_components() if components is None else components
    stop = max(s.stop for s in components.values())
    if stop > table.shape[1]:
        raise ConfigError(f"the components span {stop} columns but the attribution has {table.shape[1]}")
    return {name: table[:, s].mean(1).tolist() for name, s in components.items()}


# ------------------------------------------------------------------ periodicity
def autocorrelation(series: torch.Tensor, max_lag: int, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Pooled autocorrelation of ``series`` ``(T, envs, channels)`` for lags ``0..max_lag``.

    Each env's valid stretch (``valid`` ``(T, envs)``, a prefix: the steps before its
    episode ended; None: all) is demeaned on its own; the lagged products and the
    variances are summed over envs before dividing, so longer stretches weigh more. A
    channel without variance has autocorrelation 0 beyond lag 0.

    Returns:
        ``(max_lag + 1, channels)``, 1 at lag 0.

    Examples:
        >>> import torch
        >>> t = torch.arange(200.0)
        >>> acf = autocorrelation(torch.sin(2 * torch.pi * t / 20)[:, None, None], 25)
        >>> int(acf[5:].argmax()) + 5, round(float(acf[20, 0]), 2)
        (20, 0.9)
    """
    if series.dim() == 2:
        series = series[:, None]
    steps, envs, channels = series.shape
    valid = torch.ones(steps, envs, dtype=torch.bool) if valid is None else valid.bool().cpu()
    x = series.detach().double().cpu()
    num = torch.zeros(max_lag + 1, channels, dtype=torch.float64)
    var = torch.zeros(channels, dtype=torch.float64)
    for e in range(envs):
        length = int(valid[:, e].sum())
        if length < 2:
            continue
        s = x[:length, e] - x[:length, e].mean(0)
        var += (s * s).sum(0)
        for lag in range(min(max_lag, length - 1) + 1):
            num[lag] += (s[: length - lag] * s[lag:]).sum(0)
    acf = torch.where(var > 1e-12, num / var.clamp_min(1e-12), torch.zeros_like(num))
    acf[0] = 1.0
    return acf


def _first_peak(acf: torch.Tensor, min_lag: int, ratio: float = 0.8) -> tuple[int | None, float]:
    # The shortest lag whose local maximum reaches `ratio` of the highest one at or beyond
    # min_lag: a periodic signal peaks at every multiple of its period, nearly as high.
    # No peak above zero (a barely trained gate: all local maxima negative, or NaN for a
    # constant one) is no period: the ratio rule would then pick nothing.
    peaks = [(lag, float(acf[lag])) for lag in range(max(min_lag, 1), acf.shape[0] - 1)
             if acf[lag] >= acf[lag - 1] and acf[lag] >= acf[lag + 1] and float(acf[lag]) > 0]
    if not peaks:
        return None, float("nan")
    highest = max(value for _, value in peaks)
    return next(((lag, value) for lag, value in peaks if value >= ratio * highest), (None, float("nan")))


def gate_periodicity(
    gates: torch.Tensor,
    contacts: torch.Tensor,
    dt: float,
    *,
    valid: torch.Tensor | None = None,
    min_period_s: float = 0.1,
    max_period_s: float = 1.0,
) -> dict[str, Any]:
    """Is there a gait cycle in the gates? The gait period from the feet, each expert's autocorrelation there.

    The gait period is the lag of the first autocorrelation peak of the foot contacts
    (mean over the feet) between ``min_period_s`` and ``max_period_s`` that reaches 0.8 of
    the highest peak there (a periodic signal peaks at every multiple of its period);
    for a trot, one stride (a foot's contact, swing and next contact). For each expert
    the gate's autocorrelation at that lag and its own peak (the same rule) are given;
    ``significance`` is ``2 / sqrt(steps)``, the usual bound of white noise.

    Args:
        gates: ``(T, envs, n)`` or ``(T, n)``.
        contacts: ``(T, envs, 4)`` or ``(T, 4)``, 0/1.
        dt: the policy step (s).
        valid: ``(T, envs)``, the steps before each env's end (None: all).
        min_period_s, max_period_s: the range of periods searched.

    Returns:
        ``gait_period_steps`` and ``gait_period_s`` (None without a peak), ``contact_acf_at_period``,
        ``acf_at_gait_period`` (per expert), ``peak_lag_steps`` and ``peak_acf`` (per expert,
        None/NaN without a peak), ``significance``, ``steps``, and the curves ``gate_acf``
        ``(lags, n)`` and ``contact_acf`` ``(lags,)`` as lists.

    Examples:
        >>> import torch
        >>> t = torch.arange(300.0)
        >>> feet = (torch.sin(2 * torch.pi * t / 20) > 0).float()[:, None].expand(300, 4)
        >>> gates = torch.stack([torch.cos(2 * torch.pi * t / 20), torch.rand(300)], -1)
        >>> p = gate_periodicity(gates, feet, dt=0.02)
        >>> p["gait_period_steps"], p["acf_at_gait_period"][0] > 0.8, abs(p["acf_at_gait_period"][1]) < 0.3
        (20, True, True)
    """
    if gates.dim() == 2:
        gates, contacts = gates[:, None], contacts[:, None]
        valid = None if valid is None else valid[:, None]
    min_lag = max(1, round(min_period_s / dt))
    max_lag = max(min_lag + 1, round(max_period_s / dt))
    contact_acf = autocorrelation(contacts.float(), max_lag + 1, valid).mean(1)
    gate_acf = autocorrelation(gates, max_lag + 1, valid)
    period, contact_peak = _first_peak(contact_acf[: max_lag + 2], min_lag)
    peaks = [_first_peak(gate_acf[: max_lag + 2, i], min_lag) for i in range(gate_acf.shape[1])]
    steps = int(valid.sum()) if valid is not None else gates.shape[0] * gates.shape[1]
    return {
        "gait_period_steps": period,
        "gait_period_s": None if period is None else period * dt,
        "contact_acf_at_period": contact_peak,
        "acf_at_gait_period": [float("nan") if period is None else float(gate_acf[period, i])
                               for i in range(gate_acf.shape[1])],
        "peak_lag_steps": [lag for lag, _ in peaks],
        "peak_acf": [value for _, value in peaks],
        "significance": 2 / math.sqrt(max(steps, 1)),
        "steps": steps,
        "gate_acf": gate_acf.tolist(),
        "contact_acf": contact_acf.tolist(),
    }
