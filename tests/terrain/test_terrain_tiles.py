"""Every type at difficulty 0 and 1 has the advertised obstacle heights and gaps.

Figures are measured on the built terrain (the height map, which other tests
tie to MuJoCo ray casts), not read back from the generator's own records.
"""

import numpy as np
import pytest
import torch

from parkour_torchrl.terrain import TerrainConfig, TerrainGrid
from parkour_torchrl.terrain.geometry import lerp

NUM_SEEDS = 3  # columns of the same type, drawn independently


def _grid(terrain_type: str, **changes) -> TerrainGrid:
    cfg = TerrainConfig(num_rows=2, num_cols=NUM_SEEDS, types=(terrain_type,), weights=(1.0,), **changes)
    return TerrainGrid(cfg, seed=1)


def _profile(grid, row, col, y, x_from, x_to):
    """Heights at cell centres along x (tile frame) at tile-frame y, and their x."""
    hs = grid.horizontal_scale
    i0, i1 = int(x_from / hs), int(np.ceil(x_to / hs))
    xs = (np.arange(i0, i1) + 0.5) * hs
    y_cell = (np.floor(y / hs) + 0.5) * hs
    pts = torch.tensor([[row * grid.cfg.tile_length + x, col * grid.cfg.tile_width + y_cell] for x in xs])
    return xs, grid.height_at(pts).numpy()


def _runs(mask):
    """(start, length) of the runs of True in a 1-d boolean array."""
    padded = np.concatenate([[False], mask, [False]]).astype(int)
    starts = np.flatnonzero(np.diff(padded) == 1)
    ends = np.flatnonzero(np.diff(padded) == -1)
    return list(zip(starts, ends - starts))


def _local_goals(grid, row, col):
    g = grid.goals[row, col].numpy().astype(np.float64)
    g[:, 0] -= row * grid.cfg.tile_length
    g[:, 1] -= col * grid.cfg.tile_width
    return g


def _tile_heights(grid, row, col):
    nx = int(round(grid.cfg.tile_length / grid.horizontal_scale))
    ny = int(round(grid.cfg.tile_width / grid.horizontal_scale))
    return grid.height_map[row * nx:(row + 1) * nx, col * ny:(col + 1) * ny].numpy()


@pytest.mark.parametrize("row, difficulty", [(0, 0.0), (1, 1.0)])
def test_box_heights(row, difficulty):
    grid = _grid("box")
    expected = lerp(grid.cfg.type_config("box").height, difficulty)
    for col in range(NUM_SEEDS):
        goals = _local_goals(grid, row, col)
        np.testing.assert_allclose(goals[1:-1, 2], expected, atol=1e-5)
        assert _tile_heights(grid, row, col).max() == pytest.approx(expected, abs=1e-5)
        # the robot climbs up onto every box and down again: ground between boxes
        xs, h = _profile(grid, row, col, goals[1, 1], goals[0, 0], goals[-1, 0])
        assert len(_runs(h > expected / 2)) >= 1
        assert h.min() == pytest.approx(0.0, abs=1e-5)
    assert expected == pytest.approx(0.12 if difficulty == 0 else 0.48)


@pytest.mark.parametrize("row, difficulty", [(0, 0.0), (1, 1.0)])
def test_step_rises(row, difficulty):
    grid = _grid("step")
    rise = lerp(grid.cfg.type_config("step").height, difficulty)
    for col in range(NUM_SEEDS):
        goals = _local_goals(grid, row, col)
        # three rises up, a level tread, three down (EP)
        np.testing.assert_allclose(goals[1:-1, 2], rise * np.array([1, 2, 3, 3, 2, 1]), atol=1e-5)
        assert _tile_heights(grid, row, col).max() == pytest.approx(3 * rise, abs=1e-5)
    assert rise == pytest.approx(0.1 if difficulty == 0 else 0.45)


@pytest.mark.parametrize("row, difficulty", [(0, 0.0), (1, 1.0)])
def test_gap_widths_and_depth(row, difficulty):
    grid = _grid("gap")
    width = lerp(grid.cfg.type_config("gap").width, difficulty)
    hs = grid.horizontal_scale
    for col in range(NUM_SEEDS):
        goals = _local_goals(grid, row, col)
        np.testing.assert_allclose(goals[:, 2], 0.0, atol=1e-5)
        depth = -_tile_heights(grid, row, col).min()
        assert grid.cfg.type_config("gap").depth[0] <= depth <= grid.cfg.type_config("gap").depth[1]
        # between consecutive walkway goals lies exactly one gap of the advertised width
        for k in range(1, 6):
            y = (goals[k, 1] + goals[k + 1, 1]) / 2  # inside both walkways
            xs, h = _profile(grid, row, col, y, goals[k, 0], goals[k + 1, 0])
            runs = _runs(h < -0.1)
            assert len(runs) == 1, (col, k, runs)
            assert runs[0][1] * hs == pytest.approx(width, abs=1e-6)
    assert width == pytest.approx(0.1 if difficulty == 0 else 0.8)


@pytest.mark.parametrize("row, difficulty", [(0, 0.0), (1, 1.0)])
def test_hurdle_heights(row, difficulty):
    grid = _grid("hurdle")
    hurdle = grid.cfg.type_config("hurdle")
    low, high = lerp(hurdle.height_low, difficulty), lerp(hurdle.height_high, difficulty)
    thickness = lerp(hurdle.thickness, difficulty)
    hs = grid.horizontal_scale
    for col in range(NUM_SEEDS):
        goals = _local_goals(grid, row, col)
        np.testing.assert_allclose(goals[:, 2], 0.0, atol=1e-5)  # goals stand between hurdles
        for k in range(1, 7):
            xs, h = _profile(grid, row, col, goals[k, 1], goals[k, 0], goals[k + 1, 0])
            runs = _runs(h > 0.05)
            assert len(runs) == 1, (col, k, runs)
            start, length = runs[0]
            assert length * hs == pytest.approx(thickness, abs=hs / 2 + 1e-6)
            assert low - 1e-6 <= h[start:start + length].max() <= high + 1e-6
    assert (low, high) == pytest.approx((0.1, 0.15) if difficulty == 0 else (0.2, 0.4))


@pytest.mark.parametrize("row, difficulty", [(0, 0.0), (1, 1.0)])
def test_pad_lengths_and_tilt(row, difficulty):
    grid = _grid("pads")
    cfg, pads = grid.cfg, grid.cfg.type_config("pads")
    incline = lerp(pads.incline, difficulty)
    length_range = (lerp(pads.length_low, difficulty), lerp(pads.length_high, difficulty))
    hs = grid.horizontal_scale
    for col in range(NUM_SEEDS):
        goals = _local_goals(grid, row, col)
        mid = cfg.tile_width / 2
        depth = -_tile_heights(grid, row, col).min()
        assert pads.pit_depth[0] <= depth <= pads.pit_depth[1]
        sides = []
        for k in range(1, 7):
            gx, gy, gz = goals[k]
            assert gz == pytest.approx(0.0, abs=1e-5)
            side = np.sign(gy - mid)
            sides.append(side)
            # the pad's surface rises towards its outer side by `incline` at the edge
            pts = torch.tensor([[row * cfg.tile_length + gx, col * cfg.tile_width + gy + side * dy]
                                for dy in (-0.3, 0.3)])
            lo, hi = grid.height_at(pts).numpy()
            slope = incline / (pads.width / 2)
            assert hi == pytest.approx(slope * 0.3, abs=2e-3)
            assert lo == pytest.approx(-slope * 0.3, abs=2e-3)
            # along x on the pad's outer half, out of reach of its neighbours, over the pit
            xs, h = _profile(grid, row, col, gy + side * 0.45, gx - 1.0, gx + 1.0)
            (start, length), = [r for r in _runs(h > -0.1) if xs[r[0]] <= gx < xs[r[0]] + r[1] * hs]
            left, right = gx - (xs[start] - hs / 2), xs[start] + (length - 0.5) * hs - gx
            # a pad may touch the start or final platform on one side, never on both
            assert length_range[0] / 2 - hs <= min(left, right) <= length_range[1] / 2 + hs
        # pads alternate from side to side
        assert all(a == -b for a, b in zip(sides[:-1], sides[1:]))
    assert incline == pytest.approx(0.0 if difficulty == 0 else 0.25)


@pytest.mark.parametrize("row", [0, 1])
def test_flat_is_flat(row):
    grid = _grid("flat")
    for col in range(NUM_SEEDS):
        assert np.abs(_tile_heights(grid, row, col)).max() < 1e-6
        assert bool(grid.is_flat[row, col])


def test_only_flat_tiles_are_flat(grid):
    for c, t in enumerate(grid.col_types):
        assert bool(grid.is_flat[:, c].all()) == (t == "flat")
        assert bool(grid.is_flat[:, c].any()) == (t == "flat")


def test_roughness_is_eps_per_tile_noise_over_the_whole_tile():
    """EP (terrain.py, Terrain.add_roughness): h ~ u[0.02, 0.06] per tile, +-h in 5 mm steps, everywhere."""
    cfg = TerrainConfig(num_rows=3, num_cols=6, roughness=(0.02, 0.06))
    rough, smooth = TerrainGrid(cfg, seed=4), TerrainGrid(cfg.replace(roughness=0.0), seed=4)
    heights = rough.roughness_heights
    assert heights.shape == (3, 6) and (heights >= 0.02).all() and (heights <= 0.06).all()
    assert len(set(heights.flatten().tolist())) == 18  # one draw per tile
    nx, ny = 360, 80
    noise = (rough.height_map - smooth.height_map).double().numpy()
    for r in range(3):
        for c in range(6):
            tile = noise[r * nx:(r + 1) * nx, c * ny:(c + 1) * ny]
            h = float(heights[r, c])
            # within +-h, at least half of it reached, on 5 mm steps (float32 map: 1e-6)
            assert np.abs(tile).max() <= h + 1e-6 and np.abs(tile).max() >= h / 2 - 0.005
            np.testing.assert_allclose(tile / 0.005, np.round(tile / 0.005), atol=1e-3)
            # noise on obstacle tops and pit floors alike: the whole tile, not only the ground at 0 m
            base = smooth.height_map[r * nx:(r + 1) * nx, c * ny:(c + 1) * ny].numpy()
            off_ground = np.abs(base) > 0.05
            if off_ground.any():
                assert np.abs(tile[off_ground]).max() > 0
    # the obstacles are the smooth grid's: the roughness has its own random stream
    for r in range(3):
        for c in range(6):
            np.testing.assert_array_equal(rough.layouts[r][c].centers, smooth.layouts[r][c].centers)


def test_roughness_varies_at_eps_horizontal_scale():
    """Samples 7.5 cm apart (EP downsampled_scale), linearly interpolated: neighbouring cells stay close."""
    grid = TerrainGrid(TerrainConfig(num_rows=1, num_cols=1, types=("flat",), weights=(1.0,), roughness=0.04),
                       seed=0)
    noise = grid.height_map.double().numpy()
    step_x = np.abs(np.diff(noise, axis=0))
    # between two cells 5 cm apart the linear field moves at most 2 x 0.04 x 5 / 7.5 m, plus rounding
    assert step_x.max() <= 0.08 * 0.05 / 0.075 + 0.005 + 1e-6
    assert step_x.mean() > 0.005  # rough, not flat
    # uncorrelated beyond a few samples: the mean over the tile stays near 0
    assert abs(noise.mean()) < 0.005


def test_roughness_is_a_function_of_the_seed():
    cfg = TerrainConfig(num_rows=2, num_cols=6, roughness=(0.02, 0.06))
    a, b, other = TerrainGrid(cfg, seed=7), TerrainGrid(cfg, seed=7), TerrainGrid(cfg, seed=8)
    assert torch.equal(a.height_map, b.height_map)
    assert not torch.equal(a.height_map, other.height_map)
