"""Learning-curve plots from the CSV scalars a training run writes."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from parkour_torchrl.eval.figures import save_figure

#: ``(metric or prefix/, panel title, y label)``; a pair ``(metric, title)`` takes the title as its y label.
DEFAULT_PANELS: tuple[tuple[str, str, str], ...] = (
    ("episode/return", "mean episode return", "return"),
    ("rollout/reward", "mean reward per step", "reward per step"),
    ("terrain/mean_level", "mean terrain level", "terrain level (row)"),
    ("reward_terms/", "reward terms (mean per step)", "weighted reward per step"),
)

#: The depth student's panels (recipes/student.py): the DAgger terms, then how its envs fare.
STUDENT_PANELS: tuple[tuple[str, str, str], ...] = (
    ("train/loss_action", "action MSE to the teacher", "MSE"),
    ("train/loss_yaw", "yaw MSE to the heading", "MSE"),
    ("train/yaw_error_where_used", "yaw MSE where the estimate is used", "MSE"),
    ("train/yaw_ok_fraction", "share of steps on the estimated yaw", "fraction of steps"),
    ("yaw_heldout/", "held-out yaw MSE: the student's head vs predicting zero", "MSE"),
    ("depth_code/", "the CNN's image code: spread over the frames, share at the ELU floor", "std; fraction"),
    ("episode/return", "mean episode return (the acting policy: the teacher for algo.teacher_act_iterations)", "return"),
)

COMPARISON_METRICS: tuple[tuple[str, str, str], ...] = (
    ("episode/return", "mean episode return", "return"),
    ("reward_terms/tracking_goal_vel", "tracking_goal_vel (mean per step)", "weighted reward per step"),
    ("terrain/mean_level", "mean terrain level", "terrain level (row)"),
    ("episode/length", "mean episode length (steps)", "steps"),
)

# Below this many points a curve also draws its points: a run of one iteration is a point.
_MARKER_BELOW = 10
# Above this many points a curve gets a moving average over it (smoothing_width).
_SMOOTH_ABOVE = 200


def _panel(spec: Sequence[str]) -> tuple[str, str, str]:
    if len(spec) == 2:
        return spec[0], spec[1], spec[1]
    if len(spec) == 3:
        return tuple(spec)
    raise ValueError(f"a panel is (metric, title) or (metric, title, y label), got {spec!r}")


def _style_axis(ax, title: str, ylabel: str) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.set_title(title)
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # iterations are whole numbers
    low, high = ax.get_xlim()
    if ax.get_lines() and high - low < 1:  # one iteration: matplotlib would tick +-0.05 around it
        middle = round((low + high) / 2)
        ax.set_xlim(middle - 0.5, middle + 0.5)
        ax.set_xticks([middle])
    ax.grid(alpha=0.3)


def _panel_grid(plt, n: int, legend_room: bool = False):
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    # legend_room: a legend right of a panel, outside its curves, needs the width
    return plt.subplots(rows, cols, figsize=((7.5 if legend_room else 6) * cols, 3.5 * rows), squeeze=False)


def _save_figure(fig, axes, n_used: int, out_path: str | os.PathLike, title: str | None) -> Path:
    for ax in list(axes.flat)[n_used:]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    return save_figure(fig, out_path, bbox_inches="tight")  # "tight" keeps a legend outside its axes


def read_scalars(scalars_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """Reads every ``<name>.csv`` (``step,value`` lines) under a CSVLogger ``scalars`` directory.

    Returns:
        ``name -> (n, 2)`` arrays of (step, value), sorted by step; names keep their
        sub-directories (``"reward_terms/tracking_goal_vel"``).

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp()); (d / "loss").mkdir()
        >>> _ = (d / "loss" / "total.csv").write_text("0,1.5\\n1,1.0\\n")
        >>> read_scalars(d)["loss/total"].tolist()
        [[0.0, 1.5], [1.0, 1.0]]
    """
    scalars_dir = Path(scalars_dir)
    if not scalars_dir.is_dir():
        raise FileNotFoundError(f"no scalars directory at {scalars_dir}")
    out = {}
    for path in sorted(scalars_dir.rglob("*.csv")):
        rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
        if not rows:
            continue
        arr = np.array([[float(s), float(v)] for s, v in rows])
        arr = arr[np.argsort(arr[:, 0], kind="stable")]
        out[path.relative_to(scalars_dir).with_suffix("").as_posix()] = arr
    return out


def plot_run_curves(run_dir: str | os.PathLike, exp_name: str, **kwargs) -> Path | None:
    """``<run_dir>/learning_curves.png`` from a run's CSV scalars, if it has written any.

    What a recipe draws when its run ends, however it ended; ``kwargs`` go to
    :func:`plot_learning_curves` (``panels``, ``title``).
    """
    from parkour_torchrl.utils.loggers import csv_scalars_dir

    scalars = csv_scalars_dir(run_dir, exp_name)
    if not (scalars.is_dir() and any(scalars.rglob("*.csv"))):
        return None
    return plot_learning_curves(scalars, Path(run_dir) / "learning_curves.png", **kwargs)


def plot_learning_curves(
    scalars_dir: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    panels: Sequence[tuple[str, str]] = DEFAULT_PANELS,
    title: str | None = None,
) -> Path:
    """Writes a PNG with one panel per metric (return, terrain level, reward terms...).

    A panel key ending with ``/`` plots every scalar under that prefix (e.g. each
    reward term) on one axis, with its legend right of the axis. The x axis counts whole
    iterations; a short run draws its points (one iteration: one point), a long one its
    moving average over the faint raw curve (:func:`smoothing_width`). Missing metrics
    give an empty panel saying so.

    Args:
        scalars_dir: a CSVLogger ``scalars`` directory (:func:`parkour_torchrl.utils.csv_scalars_dir`).
        out_path: the PNG to write.
        panels: ``(metric or prefix/, panel title, y label)`` (or ``(metric, title)``).
        title: the figure title.

    Returns:
        The PNG path.

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp()); (d / "episode").mkdir()
        >>> _ = (d / "episode" / "return.csv").write_text("0,1\\n1,2\\n")
        >>> plot_learning_curves(d, d / "curves.png").suffix
        '.png'
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = _draw_learning_curves(plt, read_scalars(scalars_dir), panels)
    return _save_figure(fig, axes, len(panels), out_path, title)


def smoothing_width(points: int) -> int:
    """The trailing moving average a learning-curve panel draws over a curve of ``points`` iterations.

    1 (the raw curve alone) up to 200 points; above, a 50th of the run (a 1,800-iteration
    DAgger run: 36), drawn over the raw curve, which stays in the panel, faint.

    Examples:
        >>> smoothing_width(150), smoothing_width(1834)
        (1, 36)
    """
    return 1 if points <= _SMOOTH_ABOVE else points // 50


def _draw_learning_curves(plt, scalars: Mapping[str, np.ndarray], panels: Sequence[Sequence[str]]):
    panels = [_panel(p) for p in panels]
    many = [key for key, _, _ in panels if key.endswith("/") and sum(k.startswith(key) for k in scalars) > 1]
    fig, axes = _panel_grid(plt, len(panels), legend_room=bool(many))
    # tab20: the 14 reward terms of Table III get distinct colours (the default cycle has 10)
    colours = plt.get_cmap("tab20").colors
    for ax, (key, panel_title, ylabel) in zip(axes.flat, panels):
        names = [k for k in scalars if k.startswith(key)] if key.endswith("/") else [key] * (key in scalars)
        for i, name in enumerate(names):
            arr = scalars[name]
            label = name.removeprefix(key) if key.endswith("/") else None
            # tab20 pairs a dark and a light shade of each hue: up to 10 curves, one hue each
            colour = colours[(2 * i if len(names) <= 10 else i) % len(colours)]
            width = smoothing_width(len(arr))
            if width > 1:  # a long run's per-iteration noise hid its trend: the raw curve faint, its mean over it
                ax.plot(arr[:, 0], arr[:, 1], color=colour, alpha=0.25, linewidth=0.8)
                mean = np.convolve(arr[:, 1], np.ones(width) / width, mode="valid")
                ax.plot(arr[width - 1:, 0], mean, label=label, color=colour, linewidth=1.6)
            else:
                ax.plot(arr[:, 0], arr[:, 1], label=label, color=colour,
                        marker="o" if len(arr) < _MARKER_BELOW else None, markersize=3)
        if not names:
            ax.text(0.5, 0.5, f"no data for {key!r}", ha="center", va="center", transform=ax.transAxes)
        elif key in many:
            # outside the axes, right of the curves: 14 terms over the curves hid them
            ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        _style_axis(ax, panel_title, ylabel)
    return fig, axes


def plot_run_comparison(
    runs: Mapping[str, str | os.PathLike],
    out_path: str | os.PathLike,
    *,
    metrics: Sequence[tuple[str, str]] = COMPARISON_METRICS,
    baselines: Mapping[str, Mapping[str, float]] | None = None,
    smooth: int = 1,
    title: str | None = None,
) -> Path:
    """Writes a PNG overlaying several runs, one panel per metric.

    Args:
        runs: ``label -> scalars directory`` of each run (CSVLogger ``scalars`` dirs).
        out_path: the PNG to write.
        metrics: ``(metric, panel title, y label)`` (or ``(metric, title)``).
        baselines: ``label -> {metric: value}`` drawn as dashed horizontal lines (e.g.
            the output of ``recipes/random_baseline.py``).
        smooth: width of a trailing moving average over iterations (1: raw).
        title: the figure title.

    Returns:
        The PNG path.

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> for run in ("a", "b"):
        ...     (d / run / "episode").mkdir(parents=True)
        ...     _ = (d / run / "episode" / "return.csv").write_text("0,1\\n1,2\\n")
        >>> plot_run_comparison({"a": d / "a", "b": d / "b"}, d / "cmp.png",
        ...                     baselines={"random": {"episode/return": 0.5}}).name
        'cmp.png'
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("runs must name at least one run")
    if smooth < 1:
        raise ValueError(f"smooth must be >= 1, got {smooth}")
    data = {label: read_scalars(path) for label, path in runs.items()}
    metrics = [_panel(m) for m in metrics]
    fig, axes = _panel_grid(plt, len(metrics))
    for ax, (key, panel_title, ylabel) in zip(axes.flat, metrics):
        for label, scalars in data.items():
            if key in scalars:
                arr = scalars[key]
                y = np.convolve(arr[:, 1], np.ones(smooth) / smooth, mode="valid") if len(arr) >= smooth else arr[:, 1]
                ax.plot(arr[len(arr) - len(y):, 0], y, label=label,
                        marker="o" if len(y) < _MARKER_BELOW else None, markersize=3)
        for label, values in (baselines or {}).items():
            if key in values:
                ax.axhline(values[key], linestyle="--", color="grey", label=label)
        _style_axis(ax, panel_title, ylabel)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, f"no data for {key!r}", ha="center", va="center", transform=ax.transAxes)
    return _save_figure(fig, axes, len(metrics), out_path, title)
