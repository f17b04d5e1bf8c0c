import numpy as np
import pytest

from parkour_torchrl.eval import plot_learning_curves, read_scalars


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
