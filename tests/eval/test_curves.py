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
