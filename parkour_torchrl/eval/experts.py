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
* :func:`record_rollout` runs a policy on a :class:`~parkour_torchrl.envs.ParkourEnv`
  and records per step the gates, the MoE's input, the actor input, the raw foot
  contacts (from the simulator's contact sensors, not the noised/flipped observation),
  the base and foot positions and each env's terrain type;
* :func:`utilisation_report`, :func:`gate_attribution` and :func:`gate_periodicity`
  reduce what was recorded; :func:`plot_utilisation`, :func:`plot_gate_series` and
  :func:`plot_attribution` draw it (matplotlib, Agg), :func:`utilisation_markdown`,
  :func:`periodicity_markdown` and :func:`attribution_markdown` print it.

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
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from parkour_torchrl import layout
from parkour_torchrl._attributes import eval_mode, set_attribute
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.figures import save_figure
from parkour_torchrl.modules.input_grad import InputColumnsGradLinear
from parkour_torchrl.modules.moe import SparseMoE
from parkour_torchrl.utils.metrics import expert_utilisation

__all__ = [
    "ATTRIBUTION_TARGETS",
    "GateRecorder",
    "actor_input_components",
    "attribution_by_component",
    "autocorrelation",
    "attribution_markdown",
        "find_sparse_moe",
    "gate_attribution",
    "gate_periodicity",
    "plot_attribution",
    "plot_gate_series",
    "periodicity_markdown",
    "plot_utilisation",
    "record_rollout",
    "utilisation_markdown",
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
        inputs: ``(tokens, width)``: e.g. the actor inputs recorded by :func:`record_rollout`.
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


# ------------------------------------------------------------------ rollout
def record_rollout(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    module: nn.Module,
    steps: int,
    *,
    layer: str | None = None,
    seed: int | None = 0,
    noise: bool = False,
    keep_inputs: bool = True,
    progress: bool = False,
    desc: str = "rollout",
) -> dict[str, Any]:
    """Runs ``policy`` deterministically for ``steps`` and records the MoE's gates with the robot's state.

    ``module`` is the part of ``policy`` holding the MoE (for the teacher,
    ``model.actor.net``, whose input is the 591-wide actor input); it is hooked by a
    :class:`GateRecorder`. The env is used as :func:`~parkour_torchrl.eval.evaluate_locomotion`
    does: curriculum frozen, noise off unless ``noise``, modules in eval mode (no routing
    noise), the policy's deterministic action, one episode per env from a seeded reset
    (``seed`` None: no reseeding) and no reset after an env's first end (``valid`` marks
    the steps before it). Foot contacts are the simulator's raw contacts of each step
    (contact-sensor force above ``go2.FOOT_CONTACT_THRESHOLD_N``; not the filtered,
    possibly flipped observation).

    Args:
        env: a ParkourEnv or a ``TransformedEnv`` around one, with the policy's transforms.
        policy: reads the env's tensordict, writes ``"action"``; runs ``module`` once a step.
        module: the MoE-holding module to hook.
        steps: policy steps.
        layer: which MoE layer, when ``module`` holds several.
        seed: seeds the env before the evaluated reset.
        noise: keep the env's stochastic transforms on.
        keep_inputs: also keep the MoE's input and ``module``'s input.
        progress: a tqdm bar over the steps.
        desc: the bar's label.

    Returns:
        Tensors with leading dims ``(steps, envs)``: ``gates`` (n), ``moe_inputs`` and
        ``inputs`` (with ``keep_inputs``), ``contacts`` (4, bool; leg order
        ``go2.LEGS``), ``base_pos`` (3, world), ``foot_pos`` (4, 3: the foot spheres'
        centres, world), ``goal_index``, ``valid`` (bool), all after each step; ``fell``
        ``(envs,)`` (the first episode ended by a termination); ``terrain_type``,
        ``terrain_row`` (lists over envs), ``dt``, ``steps``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms
        >>> model = TeacherModel("moe")
        >>> env = TransformedEnv(ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0),
        ...                      teacher_env_transforms(noise=False))
        >>> rec = record_rollout(env, model.policy, model.actor.net, steps=3)
        >>> rec["gates"].shape, rec["inputs"].shape, rec["contacts"].shape, rec["terrain_type"]
        (torch.Size([3, 2, 16]), torch.Size([3, 2, 591]), torch.Size([3, 2, 4]), ['box', 'hurdle'])
    """
    from tqdm import tqdm

    from parkour_torchrl.envs.observations import foot_contact
    from parkour_torchrl.envs.state import StateReader
    from parkour_torchrl.eval.locomotion import parkour_base_env
    from parkour_torchrl.transforms import disable_noise, set_noise_seed

    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"steps must be an integer >= 1, got {steps!r}")
    base = parkour_base_env(env)
    reader = StateReader(base.indices, base.sim.qpos.device)
    n_env = base.num_envs
    contacts, positions, feet, goal_index, valid = [], [], [], [], []
    recorder = GateRecorder(module, layer, keep_inputs=keep_inputs)
    with contextlib.ExitStack() as stack:
        stack.enter_context(set_attribute([base], "curriculum_enabled", False))
        stack.enter_context(contextlib.nullcontext() if noise else disable_noise(env))
        stack.enter_context(eval_mode(policy))
        stack.enter_context(eval_mode(module))
        stack.enter_context(torch.no_grad())
        stack.enter_context(set_exploration_type(ExplorationType.DETERMINISTIC))
        stack.enter_context(recorder)
        env.reset()  # takes a random initial episode step, if the env has one (as evaluate_locomotion)
        if seed is not None:
            env.set_seed(seed)
            if noise:
                set_noise_seed(env, seed)
        td = env.reset()
        ended = torch.zeros(n_env, dtype=torch.bool)
        fell = torch.zeros(n_env, dtype=torch.bool)
        no_contact = torch.zeros(n_env, 4, dtype=torch.bool, device=base.sim.qpos.device)
        for _ in tqdm(range(steps), desc=desc, disable=not progress, leave=False):
            calls = len(recorder.gates)
            td = policy(td)
            if len(recorder.gates) != calls + 1:
                raise ConfigError(f"the policy ran the hooked MoE {len(recorder.gates) - calls} times in a step; "
                                  "record_rollout needs exactly one call per step")
            valid.append(~ended)
            td = env.step(td)
            state = reader.read(base.sim)
            raw, _ = foot_contact(state.foot_force, no_contact)  # raw: this step's sensors alone
            contacts.append(raw.cpu())
            positions.append(state.base_pos.detach().cpu().clone())
            feet.append(state.foot_pos.detach().cpu().clone())
            goal_index.append(base.goal_index.detach().cpu().clone())
            done = td.get(("next", "done")).reshape(n_env).cpu()
            fell |= ~ended & done & td.get(("next", "terminated")).reshape(n_env).cpu()
            ended = ended | done
            td = step_mdp(td)
    out: dict[str, Any] = {
        "gates": torch.stack([g.reshape(n_env, -1).cpu() for g in recorder.gates]),
        "contacts": torch.stack(contacts),
        "base_pos": torch.stack(positions).float(),
        "foot_pos": torch.stack(feet).float(),
        "goal_index": torch.stack(goal_index),
        "valid": torch.stack(valid),
        "fell": fell,
        "terrain_type": [base.terrain.col_types[c] for c in base.terrain_cols.tolist()],
        "terrain_row": base.terrain_levels.tolist(),
        "dt": float(base.dt),
        "steps": steps,
    }
    if keep_inputs:
        out["moe_inputs"] = torch.stack([h.reshape(n_env, -1).cpu() for h in recorder.moe_inputs])
        if recorder.inputs:
            out["inputs"] = torch.stack([x.reshape(n_env, -1).cpu() for x in recorder.inputs])
    return out


# ------------------------------------------------------------------ plots
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_utilisation(utilisation: Mapping[str, Any], path: str | Path, *, title: str = "expert utilisation") -> Path:
    """Bar chart of each expert's token share, overall and per group (:func:`utilisation_report`).

    The dashed line is the uniform share ``1/n``. Returns the PNG's path.

    Examples:
        >>> import tempfile, torch
        >>> u = utilisation_report(torch.tensor([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5]]), ["a", "b"])
        >>> plot_utilisation(u, tempfile.mkdtemp() + "/u.png").name
        'u.png'
    """
    plt = _pyplot()
    series = {"all": utilisation["overall"], **utilisation.get("by_group", {})}
    n = len(utilisation["overall"]["token_share"])
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(8, 0.6 * n + 2), 4))
    for j, (label, u) in enumerate(series.items()):
        xs = [i - 0.4 + width * (j + 0.5) for i in range(n)]
        ax.bar(xs, [100 * s for s in u["token_share"]], width,
               label=f"{label} ({u['tokens']} tokens)", color="black" if label == "all" else None)
    ax.axhline(100 / n, color="grey", linestyle="--", linewidth=1, label="uniform")
    ax.set_xticks(range(n))
    ax.set_xlabel("expert")
    ax.set_ylabel("share of routed tokens (%)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path, dpi=120)


def plot_gate_series(
    gates: torch.Tensor,
    contacts: torch.Tensor,
    dt: float,
    path: str | Path,
    *,
    events: Mapping[str, float] | None = None,
    experts: Sequence[int] | None = None,
    legs: Sequence[str] | None = None,
    title: str = "gates during a trial",
) -> Path:
    """The paper's Fig. 4a: each expert's gate per step, under the feet's contact phases.

    Args:
        gates: ``(T, n)`` of one env.
        contacts: ``(T, 4)`` raw contacts of the same env (a bar where a foot is down).
        dt: the policy step (s).
        path: the PNG to write.
        events: label -> time (s), drawn as vertical lines (e.g. reaching the box).
        experts: which experts to draw (default all), one row each.
        legs: the feet's labels (default ``go2.LEGS``).
        title: the figure's title.

    Examples:
        >>> import tempfile, torch
        >>> p = plot_gate_series(torch.rand(50, 4), torch.rand(50, 4) > 0.5, 0.02,
        ...                      tempfile.mkdtemp() + "/g.png", events={"box": 0.5})
        >>> p.name
        'g.png'
    """
    from parkour_torchrl.robots import go2

    plt = _pyplot()
    legs = list(go2.LEGS if legs is None else legs)
    experts = list(range(gates.shape[-1])) if experts is None else list(experts)
    steps = gates.shape[0]
    t = [i * dt for i in range(steps)]
    fig, axes = plt.subplots(len(experts) + 1, 1, sharex=True, figsize=(10, 1.2 + 0.45 * (len(experts) + 3)),
                             gridspec_kw={"height_ratios": [3] + [1] * len(experts)})
    ax = axes[0]
    for k, leg in enumerate(legs):
        down = contacts[:, k].bool().tolist()
        spans, start = [], None
        for i, d in enumerate([*down, False]):
            if d and start is None:
                start = i
            elif not d and start is not None:
                spans.append((start * dt, (i - start) * dt))
                start = None
        ax.broken_barh(spans, (len(legs) - 1 - k - 0.4, 0.8), color="black")
    ax.set_yticks(range(len(legs)))
    ax.set_yticklabels(legs[::-1])
    ax.set_ylabel("contact")
    ax.set_title(title)
    colors = plt.get_cmap("tab20")
    for row, expert in enumerate(experts, start=1):
        axes[row].fill_between(t, gates[:, expert].tolist(), color=colors(expert % 20), linewidth=0)
        axes[row].set_ylim(0, 1)
        axes[row].set_yticks([])
        axes[row].set_ylabel(str(expert), rotation=0, labelpad=10, va="center")
    for label, time in (events or {}).items():
        for a in axes:
            a.axvline(time, color="red", linewidth=0.8)
        axes[0].text(time, len(legs) - 0.45, f" {label}", color="red", fontsize=7, va="bottom")
    axes[-1].set_xlabel("time (s)")
    fig.text(0.005, 0.4, "gate of expert", rotation=90, fontsize=9)
    return save_figure(fig, path, dpi=120, h_pad=0.1)


def plot_attribution(
    by_component: Mapping[str, Mapping[str, Sequence[float]]], path: str | Path, *, title: str = "gate attribution"
) -> Path:
    """The paper's Fig. 4b: one heat map per target, experts x input components.

    Each panel shows each expert's mean ``|d target / d input|`` per component
    (:func:`attribution_by_component`) divided by that expert's largest component, so
    that every row reads as "what this expert's gate is most sensitive to" whatever
    the gate's own scale; the raw values are printed in the cells.

    Args:
        by_component: target -> {component: [n values]}.
        path: the PNG to write.
        title: the figure's title.

    Examples:
        >>> import tempfile
        >>> fig = plot_attribution({"gate": {"a": [1.0, 0.1], "b": [0.5, 0.2]}}, tempfile.mkdtemp() + "/a.png")
        >>> fig.name
        'a.png'
    """
    plt = _pyplot()
    panels = list(by_component.items())
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 7), squeeze=False)
    for ax, (target, table) in zip(axes[0], panels):
        names = list(table)
        values = torch.tensor([table[name] for name in names], dtype=torch.float64).T  # (n, components)
        scale = values.nan_to_num(0).amax(1, keepdim=True).clamp_min(1e-30)
        image = ax.imshow((values / scale).numpy(), cmap="viridis", vmin=0, vmax=1, aspect="auto")
        for i in range(values.shape[0]):
            for j in range(values.shape[1]):
                v = float(values[i, j])
                ax.text(j, i, "-" if math.isnan(v) else f"{v:.2g}", ha="center", va="center", fontsize=6,
                        color="white" if (v / float(scale[i])) < 0.6 else "black")
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels([name.replace("_", "\n") for name in names], fontsize=7)
        ax.set_yticks(range(values.shape[0]))
        ax.set_ylabel("expert")
        ax.set_title(f"{target}: mean |d {target} / d input|, row-normalised", fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.04)
    fig.suptitle(title)
    return save_figure(fig, path, dpi=120)


# ------------------------------------------------------------------ summary
def utilisation_markdown(utilisation: Mapping[str, Any]) -> str:
    """A Markdown table of :func:`utilisation_report`: each expert's use overall and per group, then the balance.

    Examples:
        >>> import torch
        >>> u = utilisation_report(torch.tensor([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5]]), ["a", "b"])
        >>> print(utilisation_markdown(u).splitlines()[2])
        | 0 | 50.0% | 25.0% | 100.0% | 0.0% |
    """
    groups = list(utilisation.get("by_group", {}))
    overall = utilisation["overall"]
    n = len(overall["selection_rate"])
    header = ["expert", "used (all)", "share (all)", *(f"used ({g})" for g in groups)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---:|" * len(header)]
    for i in range(n):
        cells = [f"{100 * overall['selection_rate'][i]:.1f}%", f"{100 * overall['token_share'][i]:.1f}%",
                 *(f"{100 * utilisation['by_group'][g]['selection_rate'][i]:.1f}%" for g in groups)]
        lines.append(f"| {i} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"tokens {overall['tokens']}, effective experts {overall['effective_experts']:.2f} of {n}, "
                 f"load CV^2 {overall['load_cv_squared']:.3f}, nearly dead experts: {overall['nearly_dead'] or 'none'}")
    return "\n".join(lines)


def periodicity_markdown(periodicity: Mapping[str, Any]) -> str:
    """The gait period and each expert's gate autocorrelation there (:func:`gate_periodicity`), as Markdown.

    Examples:
        >>> import torch
        >>> t = torch.arange(200.0)
        >>> feet = (torch.sin(2 * torch.pi * t / 20) > 0).float()[:, None].expand(200, 4)
        >>> print(periodicity_markdown(gate_periodicity(torch.cos(2 * torch.pi * t / 20)[:, None], feet, 0.02)))
        gait period 0.40 s (20 steps, contact autocorrelation 0.85); white-noise bound 0.14
        <BLANKLINE>
        | expert | gate autocorrelation at the gait period | own peak lag (steps) | own peak |
        |---:|---:|---:|---:|
        | 0 | 0.90 | 20 | 0.90 |
    """
    p = periodicity
    if p["gait_period_steps"] is None:
        return "no gait period found in the foot contacts"
    lines = [f"gait period {p['gait_period_s']:.2f} s ({p['gait_period_steps']} steps, contact "
             f"autocorrelation {p['contact_acf_at_period']:.2f}); white-noise bound {p['significance']:.2f}", "",
             "| expert | gate autocorrelation at the gait period | own peak lag (steps) | own peak |",
             "|---:|---:|---:|---:|"]
    for i, (a, lag, peak) in enumerate(zip(p["acf_at_gait_period"], p["peak_lag_steps"], p["peak_acf"])):
        lines.append(f"| {i} | {a:.2f} | {'-' if lag is None else lag} | {'-' if lag is None else f'{peak:.2f}'} |")
    if all(lag is None for lag in p["peak_lag_steps"]):
        lines += ["", "no periodic gate: no expert's gate autocorrelation peaks above zero between "
                  "the searched periods"]
    return "\n".join(lines)


def attribution_markdown(by_component: Mapping[str, Sequence[float]]) -> str:
    """An experts x components table of :func:`attribution_by_component`, as Markdown.

    Examples:
        >>> print(attribution_markdown({"proprio": [0.5], "heading": [0.25]}))
        | expert | proprio | heading |
        |---:|---:|---:|
        | 0 | 0.5 | 0.25 |
    """
    names = list(by_component)
    n = len(by_component[names[0]])
    lines = ["| expert | " + " | ".join(names) + " |", "|---:|" + "---:|" * len(names)]
    for i in range(n):
        lines.append(f"| {i} | " + " | ".join(f"{by_component[name][i]:.3g}" for name in names) + " |")
    return "\n".join(lines)
