import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import compile_tile, map_errors, ray_heights, simulation_models

from parkour_torchrl.terrain import TerrainConfig, TerrainGrid


def _tiles_of_every_type(grid, rows=None):
    rows = [0, grid.num_rows - 1] if rows is None else rows
    first_col = {t: grid.col_types.index(t) for t in dict.fromkeys(grid.col_types)}
    return [(r, c) for r in rows for c in first_col.values()]


def _random_points(grid, row, col, n, rng):
    cfg = grid.cfg
    x = row * cfg.tile_length + rng.uniform(0.05, cfg.tile_length - 0.05, n)
    y = col * cfg.tile_width + rng.uniform(0.05, cfg.tile_width - 0.05, n)
    return np.stack([x, y], -1)


def test_height_map_is_exact_at_cell_centres(grid):
    rng = np.random.default_rng(0)
    hs = grid.horizontal_scale
    for row, col in _tiles_of_every_type(grid):
        model = compile_tile(grid, row, col)
        pts = _random_points(grid, row, col, 300, rng)
        centres = (np.floor(pts / hs) + 0.5) * hs
        rays, _ = ray_heights(model, centres)
        looked_up = grid.height_at(torch.tensor(centres)).numpy()
        # 1 mm: float32 cell coordinates 180 m from the origin carry ~2e-4 cell of error
        np.testing.assert_allclose(looked_up, rays, atol=1e-3, err_msg=f"tile {row, col}")


def test_height_lookup_matches_ray_casts_at_random_points(grid):
    """Away from edges (the point's cell neighbourhood is one face) the look-up is within 1 cm."""
    rng = np.random.default_rng(1)
    hs = grid.horizontal_scale
    checked = total = 0
    for row, col in _tiles_of_every_type(grid):
        model = compile_tile(grid, row, col)
        pts = _random_points(grid, row, col, 300, rng)
        rays, geoms, normals = ray_heights(model, pts, with_normals=True)
        looked_up = grid.height_at(torch.tensor(pts)).numpy()
        # the four cell centres the bilinear look-up blends
        base = np.floor(pts / hs - 0.5)
        corners = [(base + np.array(o) + 0.5) * hs for o in ((0, 0), (1, 0), (0, 1), (1, 1))]
        same_face = np.ones(len(pts), bool)
        for corner in corners:
            _, corner_geoms, corner_normals = ray_heights(model, corner, with_normals=True)
            same_face &= (corner_geoms == geoms) & (np.abs(corner_normals - normals).max(-1) < 1e-6)
        np.testing.assert_allclose(looked_up[same_face], rays[same_face], atol=0.01, err_msg=f"tile {row, col}")
        # near an edge, the look-up stays between the heights on either side
        lo = np.minimum.reduce([ray_heights(model, c)[0] for c in corners])
        hi = np.maximum.reduce([ray_heights(model, c)[0] for c in corners])
        assert (looked_up >= lo - 1e-3).all() and (looked_up <= hi + 1e-3).all()
        checked += same_face.sum()
        total += len(pts)
    assert checked > 0.8 * total  # the comparison covers most of the terrain


def test_goals_lie_on_walkable_ground(grid):
    cfg = grid.cfg
    for row in range(grid.num_rows):
        for col in range(grid.num_cols):
            goals = grid.goals[row, col].numpy().astype(np.float64)
            model = compile_tile(grid, row, col)
            rays, _ = ray_heights(model, goals[:, :2])
            np.testing.assert_allclose(goals[:, 2], rays, atol=0.01, err_msg=f"tile {row, col}")
            assert (goals[:, 2] > -0.01).all(), f"a goal of tile {row, col} is in a pit"
            assert not grid.edge_at(grid.goals[row, col, :, :2]).any(), f"a goal of tile {row, col} is on an edge"
            # on the tile, in course order, the last before the tile end
            local_x = goals[:, 0] - row * cfg.tile_length
            assert (np.diff(local_x) > 0).all()
            assert 0 < local_x[0] and local_x[-1] <= cfg.tile_length - cfg.final_margin + 1e-4
            local_y = goals[:, 1] - col * cfg.tile_width
            assert ((local_y > 0) & (local_y < cfg.tile_width)).all()
            # a robot standing there has ground under all its feet
            around = goals[:, None, :2] + np.array([[0.15, 0.1], [-0.15, 0.1], [0.15, -0.1], [-0.15, -0.1]])
            feet, _ = ray_heights(model, around.reshape(-1, 2))
            assert (np.abs(feet - goals[:, 2].repeat(4)) < 0.1).all(), f"tile {row, col}"


def test_origins_on_start_platform(grid):
    cfg = grid.cfg
    rows, cols = torch.meshgrid(torch.arange(grid.num_rows), torch.arange(grid.num_cols), indexing="ij")
    expected_x = rows * cfg.tile_length + cfg.spawn_x
    torch.testing.assert_close(grid.origins[..., 0], expected_x.float())
    torch.testing.assert_close(grid.origins[..., 2], torch.zeros(grid.num_rows, grid.num_cols))
    assert not grid.edge_at(grid.origins[..., :2]).any()
    tile_rows, tile_cols = grid.tile_of(grid.origins[..., :2])
    assert torch.equal(tile_rows, rows) and torch.equal(tile_cols, cols)


def test_edge_mask_next_to_edges_and_not_on_open_ground(grid):
    hs = grid.horizontal_scale
    cfg = grid.cfg
    box_col = grid.col_types.index("box")
    for row in (0, grid.num_rows - 1):
        for x0, x1, y0, y1 in grid.layouts[row][box_col].params["extents"]:
            wx0, wx1 = row * cfg.tile_length + x0, row * cfg.tile_length + x1
            wy = box_col * cfg.tile_width + (y0 + y1) / 2
            near = [wx0 - 1.5 * hs, wx0 - 0.5 * hs, wx0 + 0.5 * hs, wx0 + 1.5 * hs,
                    wx1 - 1.5 * hs, wx1 + 0.5 * hs]
            assert grid.edge_at(torch.tensor([[x, wy] for x in near])).all()
            far = [wx0 - 3.5 * hs, (wx0 + wx1) / 2, wx1 + 3.5 * hs]
            assert not grid.edge_at(torch.tensor([[x, wy] for x in far])).any()
    # flat tiles and the spawn platforms have no edges at all
    flat_col = grid.col_types.index("flat")
    ny = int(round(cfg.tile_width / hs))
    assert not grid.edge_mask[:, flat_col * ny:(flat_col + 1) * ny].any()
    # every x-direction jump above the threshold is covered, a small one is not
    jumps = (grid.height_map[1:] - grid.height_map[:-1]).abs()
    assert grid.edge_mask[:-1][jumps > cfg.edge_threshold].all()
    assert grid.edge_mask[1:][jumps > cfg.edge_threshold].all()


def test_edge_threshold_is_respected():
    cfg = TerrainConfig(num_rows=2, num_cols=1, types=("box",), weights=(1.0,),
                        type_configs={"box": {"height": (0.05, 0.05)}})
    assert not TerrainGrid(cfg).edge_mask.any()  # 5 cm boxes are below EP's 7.5 cm
    assert TerrainGrid(cfg.replace(type_configs={"box": {"height": (0.1, 0.1)}})).edge_mask.any()


def test_lookups_accept_any_leading_shape(grid):
    pts = grid.goals[..., :2]
    assert grid.height_at(pts).shape == pts.shape[:-1]
    assert grid.edge_at(pts).shape == pts.shape[:-1]
    assert grid.height_at(pts[0, 0, 0]).shape == ()
    with pytest.raises(ValueError, match="xy"):
        grid.height_at(torch.zeros(4, 3))
    # off the grid: EP's flat border at 0 m, whatever the border cells hold
    assert grid.height_at(torch.tensor([[-50.0, -50.0], [200.0, 20.0]])).tolist() == [0.0, 0.0]
    pit = TerrainGrid(TerrainConfig(num_rows=1, num_cols=1, types=("gap",), weights=(1.0,)))
    border_cell, beside = pit.height_at(torch.tensor([[9.0, 0.025], [9.0, -0.5]])).tolist()
    assert border_cell < -0.1 and beside == 0.0


def test_tilted_pads_end_where_the_height_map_ends_them():
    """Across the edges of tilted pads, the simulation and the height map agree.

    A pad is a box rolled about x; its side face under the raised edge leans out over
    the pit, and must not reach the next cell centre, where the map reads pit.
    """
    cfg = TerrainConfig(num_rows=2, num_cols=3, types=("pads",), weights=(1.0,))
    grid = TerrainGrid(cfg, seed=2)
    tiles = [(1, c) for c in range(3)]  # difficulty 1: the steepest tilt
    rng = np.random.default_rng(0)
    checked = 0
    for (row, col), model in zip(tiles, simulation_models(grid, tiles)):
        tile = grid.layouts[row][col]
        lo, hi = tile.box_bounds()
        pts = []
        for k in np.flatnonzero(tile.rolls != 0):
            x = rng.uniform(lo[k, 0], hi[k, 0], 100)
            edge_y = tile.centers[k, 1] + rng.choice([-1, 1], 100) * tile.half_sizes[k, 1] * np.cos(tile.rolls[k])
            pts.append(np.stack([x, edge_y + rng.uniform(-0.12, 0.12, 100)], -1))
        pts = np.concatenate(pts) + [row * cfg.tile_length, col * cfg.tile_width]
        errors, away = map_errors(grid, model, pts)
        assert away.mean() > 0.4
        assert errors[away].max() < 1e-3, (col, errors[away].max(), (errors[away] >= 1e-3).sum())
        checked += away.sum()
    assert checked > 500


def test_same_seed_same_grid_other_seed_other_grid():
    cfg = TerrainConfig(num_rows=3, num_cols=6)
    a, b, c = TerrainGrid(cfg, seed=7), TerrainGrid(cfg, seed=7), TerrainGrid(cfg, seed=8)
    assert torch.equal(a.height_map, b.height_map) and torch.equal(a.goals, b.goals)
    np.testing.assert_array_equal(a.tile_geoms([1, 2], [2, 4])["pos"], b.tile_geoms([1, 2], [2, 4])["pos"])
    assert not torch.equal(a.height_map, c.height_map)
    assert not torch.equal(a.goals, c.goals)


def test_difficulty_and_shapes(grid):
    torch.testing.assert_close(grid.difficulty, torch.arange(10) / 9.0)
    assert grid.goals.shape == (10, 10, 8, 3) and grid.goals.dtype == torch.float32
    assert grid.origins.shape == (10, 10, 3) and grid.origins.dtype == torch.float32
    assert grid.is_flat.shape == (10, 10) and grid.is_flat.dtype == torch.bool
    assert grid.height_map.shape == grid.edge_mask.shape == (10 * 360, 10 * 80)


def test_to_device_copies_tensors(grid):
    moved = grid.to("cpu")
    assert moved is not grid and moved.device == torch.device("cpu")
    assert torch.equal(moved.height_at(grid.goals[..., :2]), grid.height_at(grid.goals[..., :2]))
    assert moved.pool_size == grid.pool_size


def test_bad_seed_and_bad_layouts_raise():
    cfg = TerrainConfig(num_rows=1, num_cols=1, types=("flat",), weights=(1.0,))
    with pytest.raises(ValueError, match="seed"):
        TerrainGrid(cfg, seed=-1)
    from parkour_torchrl.terrain import TileLayout

    tile = TileLayout.flat_ground(cfg.tile_length, cfg.tile_width)
    tile.centers[0, 0] += 1.0  # the ground slab now overhangs the tile end
    with pytest.raises(ValueError, match="outside"):
        TerrainGrid.from_layouts(cfg, [[tile]])
    with pytest.raises(ValueError, match="tile_length"):
        TerrainGrid.from_layouts(cfg, [[TileLayout.flat_ground(6.0, cfg.tile_width)]])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_lookups_on_cuda_match_cpu(grid):
    pts = torch.rand(64, 132, 2, generator=torch.Generator().manual_seed(0)) * torch.tensor([180.0, 40.0])
    on_gpu = grid.to("cuda")
    assert on_gpu.height_map.is_cuda and on_gpu.goals.is_cuda
    torch.testing.assert_close(on_gpu.height_at(pts.cuda()).cpu(), grid.height_at(pts), atol=1e-4, rtol=0)
    assert torch.equal(on_gpu.edge_at(pts.cuda()).cpu(), grid.edge_at(pts))
