import numpy as np
import pytest

from parkour_torchrl.eval import read_scalars
from parkour_torchrl.eval.curves import plot_learning_curves


def _write(d, name, rows):
    path = d / f"{name}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{s},{v}\n" for s, v in rows))


def test_read_scalars_sorts_by_step_and_keeps_subdirectories(tmp_path):
    _write(tmp_path, "reward_terms/tracking_goal_vel", [(1, 0.5), (0, 0.1)])
    out = read_scalars(tmp_path)
    np.testing.assert_array_equal(out["reward_terms/tracking_goal_vel"], [[0, 0.1], [1, 0.5]])


def test_plot_writes_a_png_with_every_panel(tmp_path):
    for name in ("episode/return", "terrain/mean_level", "reward_terms/a", "reward_terms/b"):
        _write(tmp_path / "scalars", name, [(i, float(i)) for i in range(5)])
    out = plot_learning_curves(tmp_path / "scalars", tmp_path / "curves.png", title="t")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_missing_scalars_dir_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing"):
        read_scalars(tmp_path / "nothing")


def test_comparison_overlays_runs_and_baselines(tmp_path):
    from parkour_torchrl.eval import plot_run_comparison

    for run in ("moe", "mlp"):
        _write(tmp_path / run, "episode/return", [(i, float(i)) for i in range(10)])
    out = plot_run_comparison({"moe": tmp_path / "moe", "mlp": tmp_path / "mlp"}, tmp_path / "cmp.png",
                              baselines={"random": {"episode/return": 0.5}}, smooth=3)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_comparison_rejects_bad_arguments(tmp_path):
    from parkour_torchrl.eval import plot_run_comparison

    with pytest.raises(ValueError, match="runs"):
        plot_run_comparison({}, tmp_path / "x.png")
    _write(tmp_path / "a", "episode/return", [(0, 1.0)])
    with pytest.raises(ValueError, match="smooth"):
        plot_run_comparison({"a": tmp_path / "a"}, tmp_path / "x.png", smooth=0)


def _terms_run(tmp_path, iterations):
    d = tmp_path / "scalars"
    for name in ("episode/return", "rollout/reward", "terrain/mean_level",
                 *(f"reward_terms/term_{i:02d}" for i in range(14))):
        path = d / f"{name}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(f"{it},{0.1 * it + 0.01 * len(name)}\n" for it in range(iterations)))
    return d


def _figure(scalars_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from parkour_torchrl.eval.curves import DEFAULT_PANELS, _draw_learning_curves

    fig, axes = _draw_learning_curves(plt, read_scalars(scalars_dir), DEFAULT_PANELS)
    fig.canvas.draw()
    return plt, fig, list(axes.flat)


def test_learning_curves_have_integer_ticks_y_labels_and_the_legend_outside(tmp_path):
    plt, fig, axes = _figure(_terms_run(tmp_path, 3))
    try:
        for ax in axes:
            ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
            assert ticks and all(float(t).is_integer() for t in ticks), ticks  # no 0.25, 0.5 ... iterations
            assert ax.get_ylabel() and ax.get_xlabel() == "iteration"
        terms = axes[3]
        legend = terms.get_legend()
        assert legend is not None and len(legend.get_texts()) == 14
        legend_box = legend.get_window_extent()
        assert legend_box.x0 >= terms.get_window_extent().x1  # right of the axes, not over the curves
    finally:
        plt.close(fig)


def test_a_one_iteration_run_draws_points(tmp_path):
    plt, fig, axes = _figure(_terms_run(tmp_path, 1))
    try:
        for ax in axes:
            line = ax.get_lines()[0]
            assert len(line.get_xdata()) == 1 and line.get_marker() == "o"
            assert list(ax.get_xticks()) == [0]  # the one iteration, not ticks at +-0.015
    finally:
        plt.close(fig)
    out = plot_learning_curves(_terms_run(tmp_path, 1), tmp_path / "one.png")
    assert out.stat().st_size > 0


def test_a_long_run_draws_its_moving_average_over_the_faint_raw_curve(tmp_path):
    from parkour_torchrl.eval.curves import smoothing_width

    plt, fig, axes = _figure(_terms_run(tmp_path, 500))
    try:
        raw, mean = axes[0].get_lines()[:2]
        width = smoothing_width(500)
        assert width == 10 and len(raw.get_xdata()) == 500 and len(mean.get_xdata()) == 500 - width + 1
        assert raw.get_alpha() < 1 and mean.get_alpha() is None
        # a trailing mean: its first point is the mean of the first `width` iterations, at the last of them
        y = raw.get_ydata()
        assert mean.get_xdata()[0] == width - 1 and mean.get_ydata()[0] == pytest.approx(np.mean(y[:width]))
        # the legend names each term once, by its mean curve
        assert len(axes[3].get_legend().get_texts()) == 14
    finally:
        plt.close(fig)
