"""Parkour evaluation per terrain type x difficulty row of a checkpoint's training grid.

:func:`parkour_env_kwargs` sizes the training env so that every tile of its grid (each
terrain type, each difficulty row) holds ``per_tile`` envs; :func:`evaluate_parkour` runs
one deterministic episode per env there (:func:`~parkour_torchrl.eval.evaluate_locomotion`
with ``levels="spread"``) and groups the figures by tile (:func:`summarize_by_tile`):
goals reached of 8, the fall fraction, edge violations (the feet in contact on an edge
cell, summed over the episode: what the ``feet_edge`` term counts, on every row) and the
mean forward speed (forward distance / time survived). :func:`parkour_table` and
:func:`plot_parkour` report several policies side by side.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.figures import save_figure

__all__ = ["OBSTACLE_TYPES", "PARKOUR_METRICS", "evaluate_parkour", "obstacle_table", "parkour_env_kwargs",
           "parkour_table", "plot_parkour", "summarize_by_tile", "summarize_by_type", "summarize_obstacles",
           "type_table"]

#: The built-in terrain types with one obstacle to perceive at a time (``flat`` has none, ``pads`` are a course of pits).
OBSTACLE_TYPES: tuple[str, ...] = ("box", "step", "hurdle", "gap")

#: The per-tile figures of :func:`summarize_by_tile`, with their labels.
PARKOUR_METRICS: dict[str, str] = {
    "goals_reached": "goals reached (of 8)",
    "fall_fraction": "falls",
    "edge_violations": "edge violations per episode",
    "mean_speed": "forward speed (m/s)",
}


def parkour_env_kwargs(env_kwargs: Mapping[str, Any], *, per_tile: int = 4,
                       seconds: float | None = None) -> dict[str, Any]:
    """The training env's keyword arguments with ``per_tile`` envs on every tile of its grid.

    ``num_envs`` becomes ``num_rows * num_cols * per_tile``, so that EP's even column
    blocks hold ``num_rows * per_tile`` envs each, which :func:`spread_levels` then cycles
    through the rows; episodes start at step 0 and last at least ``seconds``.

    Raises:
        ConfigError: ``per_tile`` not a positive integer.

    Examples:
        >>> k = parkour_env_kwargs({"num_envs": 128, "terrain": {"num_rows": 4, "num_cols": 6},
        ...                         "episode_length_s": 10.0}, per_tile=2, seconds=20.0)
        >>> k["num_envs"], k["episode_length_s"], k["random_initial_episode_length"]
        (48, 20.0, False)
    """
    from parkour_torchrl.terrain import TerrainConfig

    if isinstance(per_tile, bool) or not isinstance(per_tile, int) or per_tile < 1:
        raise ConfigError(f"per_tile must be an integer >= 1, got {per_tile!r}")
    kwargs = dict(env_kwargs)
    terrain = kwargs.get("terrain") or {}
    if not isinstance(terrain, Mapping):  # a TerrainGrid instance
        rows, cols = terrain.num_rows, terrain.num_cols
    else:
        defaults = TerrainConfig()
        rows, cols = terrain.get("num_rows", defaults.num_rows), terrain.get("num_cols", defaults.num_cols)
    kwargs["num_envs"] = rows * cols * per_tile
    if seconds is not None:
        kwargs["episode_length_s"] = max(float(kwargs.get("episode_length_s", seconds)), float(seconds))
    kwargs["random_initial_episode_length"] = False
    return kwargs


def evaluate_parkour(
    env: EnvBase | Callable[[], EnvBase],
    policy: Callable[[TensorDictBase], TensorDictBase],
    *,
    seconds: float = 10.0,
    seed: int = 0,
    noise: bool = False,
    progress: bool = False,
    desc: str = "parkour",
) -> dict[str, Any]:
    """One deterministic episode per env, the envs spread over every row of their columns; figures per tile.

    Args:
        env: the training env (:func:`parkour_env_kwargs`), or a factory of one.
        policy: writes ``"action"``.
        seconds: episode length evaluated (s).
        seed: seeds the env (and the noise with ``noise``).
        noise: keep the env's noise transforms on.
        progress: a tqdm bar over the policy steps.
        desc: the bar's label.

    Returns:
        :func:`~parkour_torchrl.eval.evaluate_locomotion`'s result (``levels="spread"``)
        with ``by_tile``: :func:`summarize_by_tile` of its ``per_env``; ``by_type``:
        :func:`summarize_by_type` (each terrain type over its rows, with 95% intervals); and,
        where the grid has one, ``obstacles``: :func:`summarize_obstacles`.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.eval import zero_action_policy
        >>> kwargs = parkour_env_kwargs({"terrain": {"num_rows": 2, "num_cols": 1, "types": ["flat"],
        ...                                          "weights": [1.0]}, "num_threads": 1}, per_tile=1)
        >>> result = evaluate_parkour(lambda: ParkourEnv(seed=0, **kwargs), zero_action_policy(), seconds=0.2)
        >>> [(t["terrain_type"], t["row"], t["num_envs"]) for t in result["by_tile"]]
        [('flat', 0, 1), ('flat', 1, 1)]
    """
    from parkour_torchrl.eval.locomotion import evaluate_locomotion

    result = evaluate_locomotion(env, policy, seconds=seconds, seed=seed, levels="spread", noise=noise,
                                 progress=progress, desc=desc)
    result["by_tile"] = summarize_by_tile(result["per_env"])
    result["by_type"] = summarize_by_type(result["per_env"])
    if any(kind in OBSTACLE_TYPES for kind in result["per_env"]["terrain_type"]):
        result["obstacles"] = summarize_obstacles(result["per_env"])
    return result


def summarize_by_tile(per_env: Mapping[str, Sequence]) -> list[dict[str, Any]]:
    """Means of :data:`PARKOUR_METRICS` per (terrain type, row), types in order of appearance, rows ascending.

    Args:
        per_env: the ``per_env`` lists of :func:`~parkour_torchrl.eval.evaluate_locomotion`.

    Examples:
        >>> per_env = {"terrain_type": ["box", "box", "gap"], "terrain_row": [0, 0, 1],
        ...            "goals_reached": [1, 3, 0], "fell": [False, True, True], "edge_violations": [0, 4, 2],
        ...            "forward_distance": [1.0, 2.0, 0.5], "time_survived": [10.0, 5.0, 1.0]}
        >>> [(t["terrain_type"], t["row"], t["goals_reached"], t["fall_fraction"], t["mean_speed"])
        ...  for t in summarize_by_tile(per_env)]
        [('box', 0, 2.0, 0.5, 0.25), ('gap', 1, 0.0, 1.0, 0.5)]
    """
    tiles: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(per_env["terrain_type"], per_env["terrain_row"])):
        tiles.setdefault(key, []).append(i)
    order = list(dict.fromkeys(per_env["terrain_type"]))
    out = []
    for (kind, row), index in sorted(tiles.items(), key=lambda item: (order.index(item[0][0]), item[0][1])):
        def mean(values: Sequence[float]) -> float:
            return sum(values) / len(values)

        out.append({
            "terrain_type": kind, "row": int(row), "num_envs": len(index),
            "goals_reached": mean([float(per_env["goals_reached"][i]) for i in index]),
            "fall_fraction": mean([float(per_env["fell"][i]) for i in index]),
            "edge_violations": mean([float(per_env["edge_violations"][i]) for i in index]),
            # each episode's forward distance over its own duration, averaged
            "mean_speed": mean([per_env["forward_distance"][i] / per_env["time_survived"][i] for i in index]),
        })
    return out


def summarize_obstacles(per_env: Mapping[str, Sequence], types: Sequence[str] = OBSTACLE_TYPES,
                        confidence: float = 0.95) -> dict[str, Any]:
    """Goals reached and falls over the envs on obstacle tiles, each with its ``confidence`` interval.

    The goals' interval is the normal one of a mean (``z * sd / sqrt(n)``), the falls'
    the Wilson interval (:func:`~parkour_torchrl.eval.box_benchmark.success_interval`):
    two policies differ on these tiles where their intervals do not overlap.

    Examples:
        >>> per_env = {"terrain_type": ["box", "box", "flat", "gap"], "goals_reached": [2, 4, 8, 0],
        ...            "fell": [False, True, False, True]}
        >>> s = summarize_obstacles(per_env)
        >>> s["num_envs"], s["goals_reached"], s["fall_fraction"], [round(v, 2) for v in s["fall_interval"]]
        (3, 2.0, 0.6666666666666666, [0.21, 0.94])
    """
    from statistics import NormalDist

    from parkour_torchrl.eval.box_benchmark import success_interval

    index = [i for i, kind in enumerate(per_env["terrain_type"]) if kind in types]
    if not index:
        raise ConfigError(f"no env on an obstacle tile ({list(types)}); the terrain types are "
                          f"{sorted(set(per_env['terrain_type']))}")
    goals = [float(per_env["goals_reached"][i]) for i in index]
    falls = sum(bool(per_env["fell"][i]) for i in index)
    n = len(index)
    mean = sum(goals) / n
    sd = (sum((g - mean) ** 2 for g in goals) / (n - 1)) ** 0.5 if n > 1 else 0.0
    half = NormalDist().inv_cdf(0.5 + confidence / 2) * sd / n ** 0.5
    return {"types": [t for t in types if t in set(per_env["terrain_type"])], "num_envs": n,
            "goals_reached": mean, "goals_interval": (mean - half, mean + half),
            "fall_fraction": falls / n, "fall_interval": success_interval(falls, n, confidence)}


def summarize_by_type(per_env: Mapping[str, Sequence], confidence: float = 0.95) -> dict[str, dict[str, Any]]:
    """:func:`summarize_obstacles` of each terrain type alone, over all its rows, types in order of appearance.

    Where a perception ablation shows is often one type, not the obstacle tiles pooled: a
    teacher shown flat scandots may fall twice as often on the pads and no more elsewhere.

    Examples:
        >>> per_env = {"terrain_type": ["pads", "pads", "flat"], "goals_reached": [2, 1, 3],
        ...            "fell": [True, False, False]}
        >>> s = summarize_by_type(per_env)
        >>> list(s), s["pads"]["num_envs"], s["pads"]["fall_fraction"], s["flat"]["goals_reached"]
        (['pads', 'flat'], 2, 0.5, 3.0)
    """
    return {kind: summarize_obstacles(per_env, (kind,), confidence) for kind in dict.fromkeys(per_env["terrain_type"])}


def type_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`summarize_by_type` per terrain type and policy (``results[label]["by_type"]``).

    Examples:
        >>> s = {"types": ["pads"], "num_envs": 80, "goals_reached": 2.0, "goals_interval": (1.8, 2.2),
        ...      "fall_fraction": 0.31, "fall_interval": (0.22, 0.42)}
        >>> print(type_table({"policy": {"by_type": {"pads": s}}}))
        | terrain | actions | envs | goals reached (of 8), 95% | falls, 95% |
        |---|---|---:|---:|---:|
        | pads | policy | 80 | 2.00 (1.80-2.20) | 31% (22-42%) |
    """
    lines = ["| terrain | actions | envs | goals reached (of 8), 95% | falls, 95% |", "|---|---|---:|---:|---:|"]
    kinds = dict.fromkeys(kind for result in results.values() for kind in result["by_type"])
    for kind in kinds:
        for label, result in results.items():
            if kind in result["by_type"]:
                lines.append(f"| {kind} | {label} | {_interval_cells(result['by_type'][kind])} |")
    return "\n".join(lines)


def _interval_cells(s: Mapping[str, Any]) -> str:
    (glo, ghi), (flo, fhi) = s["goals_interval"], s["fall_interval"]
    return (f"{s['num_envs']} | {s['goals_reached']:.2f} ({glo:.2f}-{ghi:.2f}) | "
            f"{100 * s['fall_fraction']:.0f}% ({100 * flo:.0f}-{100 * fhi:.0f}%)")


def obstacle_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`summarize_obstacles` per policy (``results[label]["obstacles"]``).

    Examples:
        >>> s = {"types": ["box"], "num_envs": 3, "goals_reached": 2.0, "goals_interval": (1.0, 3.0),
        ...      "fall_fraction": 0.5, "fall_interval": (0.2, 0.8)}
        >>> print(obstacle_table({"policy": {"obstacles": s}}))
        | actions | envs on obstacle tiles | goals reached (of 8), 95% | falls, 95% |
        |---|---:|---:|---:|
        | policy | 3 | 2.00 (1.00-3.00) | 50% (20-80%) |
    """
    lines = ["| actions | envs on obstacle tiles | goals reached (of 8), 95% | falls, 95% |", "|---|---:|---:|---:|"]
    for label, result in results.items():
        lines.append(f"| {label} | {_interval_cells(result['obstacles'])} |")
    return "\n".join(lines)


def parkour_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`evaluate_parkour` results: one row per tile and policy.

    Examples:
        >>> tile = {"terrain_type": "gap", "row": 1, "num_envs": 4, "goals_reached": 1.5, "fall_fraction": 0.25,
        ...         "edge_violations": 3.0, "mean_speed": 0.31}
        >>> print(parkour_table({"policy": {"by_tile": [tile]}}))
        | terrain | row | actions | envs | goals reached (of 8) | falls | edge violations | speed (m/s) |
        |---|---:|---|---:|---:|---:|---:|---:|
        | gap | 1 | policy | 4 | 1.50 | 25% | 3.0 | 0.31 |
    """
    lines = ["| terrain | row | actions | envs | goals reached (of 8) | falls | edge violations | speed (m/s) |",
             "|---|---:|---|---:|---:|---:|---:|---:|"]
    by_label = {label: {(t["terrain_type"], t["row"]): t for t in result["by_tile"]} for label, result in results.items()}
    keys = list(dict.fromkeys(key for tiles in by_label.values() for key in tiles))
    for key in keys:
        for label, tiles in by_label.items():
            if key in tiles:
                t = tiles[key]
                lines.append(f"| {t['terrain_type']} | {t['row']} | {label} | {t['num_envs']} | "
                             f"{t['goals_reached']:.2f} | {100 * t['fall_fraction']:.0f}% | "
                             f"{t['edge_violations']:.1f} | {t['mean_speed']:.2f} |")
    return "\n".join(lines)


def cell_label(value: float, decimals: int) -> str:
    """A heat-map cell's number, with no ``-0.00`` (a small negative rounds to ``0.00``).

    Examples:
        >>> cell_label(-0.004, 2), cell_label(-0.006, 2), cell_label(3.14159, 1)
        ('0.00', '-0.01', '3.1')
    """
    text = f"{value:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def plot_parkour(results: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """Heat maps (terrain type x row) of each :data:`PARKOUR_METRICS` figure, one row of panels per policy.

    Returns:
        ``path``, a PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = _parkour_figure(plt, results)
    return save_figure(fig, path)


def _parkour_figure(plt, results: Mapping[str, Mapping[str, Any]]):
    import numpy as np

    labels = list(results)
    types = list(dict.fromkeys(t["terrain_type"] for r in results.values() for t in r["by_tile"]))
    rows = sorted({t["row"] for r in results.values() for t in r["by_tile"]})
    # one colour scale per metric across the policies, so that panels compare
    grids = {}
    for label in labels:
        for metric in PARKOUR_METRICS:
            grid = np.full((len(rows), len(types)), np.nan)
            for t in results[label]["by_tile"]:
                grid[rows.index(t["row"]), types.index(t["terrain_type"])] = t[metric]
            grids[label, metric] = grid
    fig, axes = plt.subplots(len(labels), len(PARKOUR_METRICS), squeeze=False,
                             figsize=(3.6 * len(PARKOUR_METRICS), 0.6 + 0.45 * len(rows) * len(labels) + 0.9 * len(labels)))
    for j, (metric, title) in enumerate(PARKOUR_METRICS.items()):
        values = np.concatenate([grids[label, metric].ravel() for label in labels])
        low, high = (0.0, 1.0) if metric == "fall_fraction" else (np.nanmin(values), np.nanmax(values))
        if not high > low:
            high = low + 1.0
        for i, label in enumerate(labels):
            ax = axes[i, j]
            image = ax.imshow(grids[label, metric], cmap="viridis", vmin=low, vmax=high, aspect="auto", origin="lower")
            for (r, c), value in np.ndenumerate(grids[label, metric]):
                if np.isfinite(value):
                    ax.text(c, r, cell_label(value, 1 if metric == "edge_violations" else 2),
                            ha="center", va="center", fontsize=7, color="w" if value < (low + high) / 2 else "k")
            ax.set_xticks(range(len(types)), types, fontsize=8)
            ax.set_yticks(range(len(rows)), rows, fontsize=8)
            ax.set_title(f"{label}: {title}", fontsize=9)
            if i == len(labels) - 1:
                ax.set_xlabel("terrain type")
            if j == 0:
                ax.set_ylabel("difficulty row")
            fig.colorbar(image, ax=ax, fraction=0.046)
    return fig
