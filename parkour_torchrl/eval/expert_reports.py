"""What the expert analysis recorded, drawn (matplotlib, Agg) and printed as Markdown tables."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from parkour_torchrl.eval.figures import save_figure

__all__ = [
    "attribution_markdown",
    "periodicity_markdown",
    "plot_attribution",
    "plot_gate_series",
    "plot_utilisation",
    "utilisation_markdown",
]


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
        >>> from parkour_torchrl.eval.experts import utilisation_report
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
        >>> from parkour_torchrl.eval.experts import utilisation_report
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
        >>> from parkour_torchrl.eval.experts import gate_periodicity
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
