"""Learning-curve plots from the CSV scalars a training run writes."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

DEFAULT_PANELS: tuple[tuple[str, str], ...] = (
    ("episode/return", "mean episode return"),
    ("rollout/reward", "mean reward per step"),
    ("terrain/mean_level", "mean terrain level"),
    ("reward_terms/", "reward terms (mean per step)"),
)

#: The depth student's panels (recipes/student.py): the DAgger terms, then how its envs fare.
STUDENT_PANELS: tuple[tuple[str, str], ...] = (
    ("train/loss_action", "action MSE to the teacher"),
    ("train/loss_yaw", "yaw MSE to the heading"),
    ("train/yaw_error_where_used", "yaw MSE where the estimate is used"),
    ("train/yaw_ok_fraction", "share of steps on the estimated yaw"),
    ("episode/return", "mean episode return (student acting)"),
)

COMPARISON_METRICS: tuple[tuple[str, str], ...] = (
    ("episode/return", "mean episode return"),
    ("reward_terms/tracking_goal_vel", "tracking_goal_vel (mean per step)"),
    ("terrain/mean_level", "mean terrain level"),
    ("episode/length", "mean episode length (steps)"),
)


def _panel_grid(plt, n: int):
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    return plt.subplots(rows, cols, figsize=(6 * cols, 3.5 * rows), squeeze=False)


def _save_figure(plt, fig, axes, n_used: int, out_path: str | os.PathLike, title: str | None) -> Path:
    for ax in list(axes.flat)[n_used:]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return out_path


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
    reward term) on one axis. Missing metrics give an empty panel saying so.

    Args:
        scalars_dir: a CSVLogger ``scalars`` directory (:func:`parkour_torchrl.utils.csv_scalars_dir`).
        out_path: the PNG to write.
        panels: ``(metric or prefix/, panel title)`` pairs.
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

    scalars = read_scalars(scalars_dir)
    fig, axes = _panel_grid(plt, len(panels))
    for ax, (key, panel_title) in zip(axes.flat, panels):
        names = [k for k in scalars if k.startswith(key)] if key.endswith("/") else [key] * (key in scalars)
        # tab20: the 14 reward terms of Table III get distinct colours (the default cycle has 10)
        colours = plt.get_cmap("tab20").colors
        for i, name in enumerate(names):
            arr = scalars[name]
            label = name.removeprefix(key) if key.endswith("/") else None
            ax.plot(arr[:, 0], arr[:, 1], label=label, color=colours[i % len(colours)])
        if not names:
            ax.text(0.5, 0.5, f"no data for {key!r}", ha="center", va="center", transform=ax.transAxes)
        elif key.endswith("/") and len(names) > 1:
            ax.legend(fontsize=6, ncol=2)
        ax.set_title(panel_title)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    return _save_figure(plt, fig, axes, len(panels), out_path, title)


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
        metrics: ``(metric, panel title)`` pairs.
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
    fig, axes = _panel_grid(plt, len(metrics))
    for ax, (key, panel_title) in zip(axes.flat, metrics):
        for label, scalars in data.items():
            if key in scalars:
                arr = scalars[key]
                y = np.convolve(arr[:, 1], np.ones(smooth) / smooth, mode="valid") if len(arr) >= smooth else arr[:, 1]
                ax.plot(arr[len(arr) - len(y):, 0], y, label=label)
        for label, values in (baselines or {}).items():
            if key in values:
                ax.axhline(values[key], linestyle="--", color="grey", label=label)
        ax.set_title(panel_title)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, f"no data for {key!r}", ha="center", va="center", transform=ax.transAxes)
    return _save_figure(plt, fig, axes, len(metrics), out_path, title)
