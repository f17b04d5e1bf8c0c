"""The grid of parkour tiles: MuJoCo geometry per tile, height map, edge mask, goals.

All tiles share one world frame: tile ``(r, c)`` covers ``x`` in
``[r L, (r + 1) L]`` and ``y`` in ``[c W, (c + 1) W]``, so that spawn points,
goals and the height map agree. A simulation carries only its own tile and the
world within ``cfg.ring_width`` of it (its *ring*: the neighbours' boxes and EP's
flat border), as the same fixed-size pool of ``P`` boxes, each in its own static
body, which :meth:`TerrainGrid.write_tile_fields` rewrites when the simulation moves
to another tile. Rough tiles (``cfg.uses_hfield``) are one MuJoCo height field per
tile instead, switched per simulation by ``geom_dataid``; :meth:`TerrainGrid.height_at`
interpolates on the triangles MuJoCo collides with.

Why the pool, the ring and one body per box, and what each costs per substep:
``docs/design.md`` (terrain) and ``docs/performance.md`` (terrain).
"""

from __future__ import annotations

import copy
from typing import Sequence

import mujoco
import numpy as np
import torch
import torch.nn.functional as F

from parkour_torchrl.terrain.config import TerrainConfig
from parkour_torchrl.terrain.generate import make_tile, roughness_field
from parkour_torchrl.terrain.geometry import NUM_GOALS
from parkour_torchrl.terrain.tiles import TileLayout

POOL_GEOM_PREFIX = "terrain_"
POOL_BODY_PREFIX = "terrain_body_"
FLOOR_GEOM = "terrain_floor"
HFIELD_PREFIX = "terrain_hfield_"
# Fields that place a pool geom; written together, they move a simulation to a tile.
# geom_sameframe matters: the compiler marks an unrotated geom as sharing its body's
# orientation, and kinematics then ignores geom_quat (a tilted pad moved into such
# a slot would lie flat).
# geom_dataid: which height field a height-field geom shows. mujoco.batch shares the
# height-field data between simulations, but this index (with the bounds above) can be
# set per simulation, so a model holding every tile's height field moves a simulation to
# a tile by pointing its one height-field geom at that tile's field. Boxes carry -1.
TILE_GEOM_FIELDS: tuple[str, ...] = (
    "geom_pos", "geom_quat", "geom_size", "geom_aabb", "geom_rbound", "geom_sameframe", "geom_dataid",
)
_SCALAR_GEOM_FIELDS = ("geom_rbound", "geom_sameframe", "geom_dataid")
TILE_FIELDS: tuple[str, ...] = TILE_GEOM_FIELDS + ("bvh_aabb",)
_PARK_DEPTH = 50.0  # parked pool boxes sit this far below the safety floor
_PARK_HALF = 0.01
_CATALOGUE_BODIES = 1000
TERRAIN_RGBA = (0.55, 0.5, 0.45, 1.0)


class TerrainGrid:
    """A grid of parkour tiles, rows by difficulty and columns by type.

    Args:
        cfg: the grid's configuration (default :class:`TerrainConfig`).
        seed: every tile is drawn from a generator seeded with
            ``(seed, row, col)``, so a grid is a function of ``(cfg, seed)``.

    Attributes:
        num_rows, num_cols: grid size.
        col_types: terrain type of each column.
        difficulty: (num_rows,) ``row / (num_rows - 1)``.
        origins: (rows, cols, 3) spawn point of each tile, world frame, on the
            start platform at ground height.
        goals: (rows, cols, 8, 3) goals, world frame, at ground height.
        is_flat: (rows, cols) whether a tile is a flat walking tile.
        height_map: (H, W) ground height at cell centres, H along x.
        edge_mask: (H, W) cells next to an x-direction jump > ``edge_threshold``,
            dilated along x by ``edge_dilation`` cells.
        horizontal_scale: cell size (m).
        map_origin: (2,) world xy of the centre of cell ``[0, 0]``.
        pool_size: P, the number of boxes every tile emits: its own, then its
            ring (the world within ``cfg.ring_width`` of it), then parked slots.

    Examples:
        >>> import torch
        >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6), seed=0)
        >>> grid.col_types
        ('box', 'step', 'gap', 'hurdle', 'pads', 'flat')
        >>> grid.height_at(grid.origins[..., :2]).shape
        torch.Size([2, 6])
        >>> bool((grid.height_at(grid.goals[..., :2]) - grid.goals[..., 2]).abs().max() < 1e-4)
        True
    """

    def __init__(self, cfg: TerrainConfig | None = None, seed: int = 0):
        cfg = TerrainConfig() if cfg is None else cfg
        if not isinstance(cfg, TerrainConfig):
            raise ValueError(f"cfg must be a TerrainConfig, got {type(cfg).__name__}")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        types = cfg.column_types()
        layouts = [
            [make_tile(cfg, types[c], cfg.difficulty(r), np.random.default_rng([seed, r, c]))
             for c in range(cfg.num_cols)]
            for r in range(cfg.num_rows)
        ]
        self.seed = seed
        self._build(cfg, layouts, seed)

    @classmethod
    def from_layouts(cls, cfg: TerrainConfig, layouts: Sequence[Sequence[TileLayout]],
                     seed: int = 0) -> "TerrainGrid":
        """A grid of tiles of the caller's (a fixed course, a custom obstacle).

        Args:
            cfg: gives the tile size, cell size, roughness, geometry, edge-mask and
                floor settings; its ``num_rows``/``num_cols``/types are ignored.
            layouts: ``layouts[r][c]`` is tile ``(r, c)``, in its own frame.
            seed: seeds the roughness (if ``cfg`` has any), as in :class:`TerrainGrid`.

        Examples:
            >>> cfg = TerrainConfig(tile_length=6.0, types=("flat",), weights=(1,),
            ...                     type_configs={"flat": {"spacing": (0.5, 0.5)}})
            >>> grid = TerrainGrid.from_layouts(cfg, [[TileLayout.flat_ground(6.0, 4.0)]])
            >>> grid.pool_size  # its ground slab, and on each of its four sides EP's flat border
            5
        """
        grid = cls.__new__(cls)
        grid.seed = None
        grid._build(cfg, layouts, seed)
        return grid

    # construction -------------------------------------------------------------
    def _build(self, cfg: TerrainConfig, layouts: Sequence[Sequence[TileLayout]], seed: int) -> None:
        rows, cols = len(layouts), len(layouts[0]) if len(layouts) else 0
        if rows == 0 or cols == 0 or any(len(row) != cols for row in layouts):
            raise ValueError("layouts must be a non-empty rows x cols nested sequence of TileLayout")
        for row in layouts:
            for tile in row:
                if abs(tile.length - cfg.tile_length) > 1e-9 or abs(tile.width - cfg.tile_width) > 1e-9:
                    raise ValueError(
                        f"layouts: a tile of {tile.length} x {tile.width} m does not match"
                        f" cfg.tile_length x cfg.tile_width = {cfg.tile_length} x {cfg.tile_width}"
                    )
                lo, hi = tile.footprint()
                if (lo < -1e-6).any() or hi[0] > tile.length + 1e-6 or hi[1] > tile.width + 1e-6:
                    raise ValueError(
                        f"layouts: a {tile.terrain_type!r} tile has a box outside its"
                        f" {tile.length} x {tile.width} m footprint (x/y from {lo} to {hi})"
                    )
        self.cfg = cfg
        self.uses_hfield = cfg.uses_hfield
        self.num_rows, self.num_cols = rows, cols
        self.layouts = tuple(tuple(row) for row in layouts)
        self.col_types = tuple(tile.terrain_type for tile in self.layouts[0])
        hs = cfg.horizontal_scale
        self.horizontal_scale = hs
        nx, ny = int(round(cfg.tile_length / hs)), int(round(cfg.tile_width / hs))

        height = np.empty((rows * nx, cols * ny), np.float64)
        # per tile, the roughness height drawn (EP Terrain.add_roughness); 0 when smooth
        self.roughness_heights = torch.zeros(rows, cols, dtype=torch.float32)
        for r in range(rows):
            for c in range(cols):
                tile_heights = self.layouts[r][c].rasterize(hs)
                # cells no box covers see the safety floor, as a ray would
                tile_heights[~np.isfinite(tile_heights)] = cfg.safety_floor_z
                if cfg.rough:
                    # its own stream, so that a rough grid has the smooth grid's obstacles
                    h, noise = roughness_field(cfg, np.random.default_rng([seed, r, c, 1]))
                    self.roughness_heights[r, c] = h
                    tile_heights = tile_heights + noise  # EP roughens the whole tile
                height[r * nx:(r + 1) * nx, c * ny:(c + 1) * ny] = tile_heights
        self.height_map = torch.as_tensor(height, dtype=torch.float32)
        self.map_origin = torch.tensor([hs / 2, hs / 2], dtype=torch.float32)
        self.edge_mask = _edge_mask(self.height_map, cfg.edge_threshold, cfg.edge_dilation)
        self.difficulty = torch.tensor(
            [r / (rows - 1) if rows > 1 else 0.0 for r in range(rows)], dtype=torch.float32
        )

        offsets = np.zeros((rows, cols, 2))
        offsets[..., 0] = np.arange(rows)[:, None] * cfg.tile_length
        offsets[..., 1] = np.arange(cols)[None, :] * cfg.tile_width
        goals_xy = np.stack([[tile.goals_xy for tile in row] for row in self.layouts]) + offsets[:, :, None]
        spawn_xy = np.stack([[tile.spawn_xy for tile in row] for row in self.layouts]) + offsets
        goals_xy = torch.as_tensor(goals_xy, dtype=torch.float32)
        spawn_xy = torch.as_tensor(spawn_xy, dtype=torch.float32)
        self.goals = torch.cat([goals_xy, self.height_at(goals_xy)[..., None]], -1)
        self.origins = torch.cat([spawn_xy, self.height_at(spawn_xy)[..., None]], -1)
        self.is_flat = torch.tensor([[tile.is_flat for tile in row] for row in self.layouts])

        if self.uses_hfield:
            self._build_hfields()
        else:
            self._build_pool(offsets)
        self._tile_fields: dict[str, np.ndarray] | None = None
        self._write_cache: dict = {}  # see _tile_writes

    def _build_hfields(self) -> None:
        """Each tile's height field: the height map over the tile and its ring.

        The vertices are the map's cell centres from ``ring`` cells before the tile
        to ``ring`` cells past it on every side, ``ring = ceil(ring_width / hs)``; off
        the grid they are EP's flat border at 0 m, as :meth:`height_at` reads. MuJoCo
        scales a height field's data to [0, 1] and puts it between the geom's
        ``z`` and ``z + size[2]``, so each field gets its window's lowest height as
        the geom's ``z`` and its range as ``size[2]``; ``size[3]``, the solid base
        below the lowest vertex, is ``ground_thickness``.
        """
        cfg, hs = self.cfg, self.horizontal_scale
        self.pool_size = 1
        ring = int(np.ceil(cfg.ring_width / hs - 1e-9))
        nx, ny = int(round(cfg.tile_length / hs)), int(round(cfg.tile_width / hs))
        self._hfield_ring = ring
        self._hfield_shape = (nx + 2 * ring, ny + 2 * ring)  # vertices along x, y
        if min(self._hfield_shape) < 2:
            raise ValueError("a height-field tile needs at least 2 x 2 cells with its ring;"
                             f" got {self._hfield_shape} (tile_length, tile_width, ring_width)")
        self._padded = np.pad(self.height_map.numpy().astype(np.float64), ring)
        rows, cols = self.num_rows, self.num_cols
        low = np.empty((rows, cols))
        span = np.empty((rows, cols))
        for r in range(rows):
            for c in range(cols):
                window = self._hfield_window(r, c)
                low[r, c], span[r, c] = window.min(), window.max() - window.min()
        self._hfield_low, self._hfield_span = low, span
        pos = np.zeros((rows, cols, 3))
        pos[..., 0] = (np.arange(rows)[:, None] + 0.5) * cfg.tile_length
        pos[..., 1] = (np.arange(cols)[None, :] + 0.5) * cfg.tile_width
        pos[..., 2] = low
        self._hfield_pos = pos
        sx, sy = self._hfield_shape
        self._hfield_size = np.stack(np.broadcast_arrays(
            (sx - 1) * hs / 2, (sy - 1) * hs / 2, np.maximum(span, 1e-4), cfg.ground_thickness), -1)

    def _hfield_window(self, row: int, col: int) -> np.ndarray:
        """(vertices along x, along y) heights of tile ``(row, col)``'s height field."""
        sx, sy = self._hfield_shape
        nx, ny = sx - 2 * self._hfield_ring, sy - 2 * self._hfield_ring
        return self._padded[row * nx:row * nx + sx, col * ny:col * ny + sy]

    def _hfield_userdata(self, row: int, col: int) -> np.ndarray:
        """Tile ``(row, col)``'s field as MuJoCo stores it: rows along y, scaled to [0, 1]."""
        window = self._hfield_window(row, col)
        span = self._hfield_span[row, col]
        scaled = (window - self._hfield_low[row, col]) / span if span > 0 else np.zeros_like(window)
        return np.ascontiguousarray(scaled.T, dtype=np.float32).ravel()

    def _build_pool(self, offsets: np.ndarray) -> None:
        """Each tile's pool: its own boxes, then its ring, then parked slots.

        The ring (``cfg.ring_width``) is every other tile's box that comes within
        ``ring_width`` of the tile, taken whole, and past the grid's sides slabs of
        EP's flat border (``height_at`` reads 0 m there too): so the world a
        simulation holds is the height map's world within that distance. Whole
        boxes rather than boxes clipped to the ring: what costs is the number of
        boxes (each its own body), not their size, and a whole box is true further
        out as well.
        """
        cfg, rows, cols = self.cfg, self.num_rows, self.num_cols
        L, W, ring = cfg.tile_length, cfg.tile_width, cfg.ring_width
        centers, halves, quats, lows, highs, owner = [], [], [], [], [], []
        for r in range(rows):
            for c in range(cols):
                tile = self.layouts[r][c]
                shift = np.array([*offsets[r, c], 0.0])
                lo, hi = tile.box_bounds()
                centers.append(tile.centers + shift)
                halves.append(tile.half_sizes)
                quats.append(tile.quats())
                lows.append(lo + shift[:2])
                highs.append(hi + shift[:2])
                owner.append(np.full(tile.num_boxes, r * cols + c))
        centers, halves, quats = np.concatenate(centers), np.concatenate(halves), np.concatenate(quats)
        lows, highs, owner = np.concatenate(lows), np.concatenate(highs), np.concatenate(owner)
        grid_hi = np.array([rows * L, cols * W])
        flat = np.array([1.0, 0.0, 0.0, 0.0])
        slots: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
        for r in range(rows):
            for c in range(cols):
                own = owner == r * cols + c
                boxes = [(centers[k], halves[k], quats[k]) for k in np.flatnonzero(own)]
                if ring > 0:
                    near_lo = offsets[r, c] - ring
                    near_hi = offsets[r, c] + np.array([L, W]) + ring
                    near = ~own & (lows < near_hi - 1e-9).all(-1) & (highs > near_lo + 1e-9).all(-1)
                    boxes += [(centers[k], halves[k], quats[k]) for k in np.flatnonzero(near)]
                    for lo, hi in _border_pieces(near_lo, near_hi, grid_hi):
                        top, bottom = 0.0, -cfg.ground_thickness
                        boxes.append((np.array([*(lo + hi) / 2, (top + bottom) / 2]),
                                      np.array([*(hi - lo) / 2, (top - bottom) / 2]), flat))
                slots.append(boxes)
        self.pool_size = P = max(len(boxes) for boxes in slots)
        pos = np.zeros((rows, cols, P, 3))
        size = np.full((rows, cols, P, 3), _PARK_HALF)
        quat = np.zeros((rows, cols, P, 4))
        quat[..., 0] = 1.0
        # parked boxes: far below the safety floor, under their own tile
        pos[..., 0] = offsets[..., 0, None] + L / 2
        pos[..., 1] = offsets[..., 1, None] + W / 2
        pos[..., 2] = cfg.safety_floor_z - _PARK_DEPTH
        for t, boxes in enumerate(slots):
            r, c = divmod(t, cols)
            for i, (center, half, q) in enumerate(boxes):
                pos[r, c, i], size[r, c, i], quat[r, c, i] = center, half, q
        self._pool_pos, self._pool_size, self._pool_quat = pos, size, quat

    # look-ups -----------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return self.height_map.device

    @staticmethod
    def _check_xy(xy: torch.Tensor) -> None:
        if xy.shape[-1] != 2:
            raise ValueError(f"xy must have a last dimension of 2 (world x, y), got shape {tuple(xy.shape)}")

    def _cell_coords(self, xy: torch.Tensor) -> torch.Tensor:
        self._check_xy(xy)
        return (xy.to(self.height_map.dtype) - self.map_origin) / self.horizontal_scale

    def height_at(self, xy: torch.Tensor) -> torch.Tensor:
        """Ground height at world points ``xy`` (..., 2), interpolated between cell centres.

        With boxes, bilinear: exact wherever the four surrounding cell centres lie on
        one flat or tilted face; within one cell of an edge it blends the two sides.
        With height fields, the surface MuJoCo collides with: MuJoCo splits each cell
        between four vertices into two triangles along the diagonal from its
        (-x, -y) to its (+x, +y) corner, and the look-up interpolates linearly on the
        same triangles (so walls read as the one-cell slopes they are there). Off
        the grid lies EP's flat border (``legged_gym/utils/terrain.py``, ``Terrain``:
        ``border_size`` of ground at 0 m around the tiles): points there read 0 m,
        as the ring slabs or height fields of the simulations at the grid's sides hold.

        Examples:
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=1, types=("flat",), weights=(1,)))
            >>> grid.height_at(torch.tensor([[1.0, 2.0], [3.0, 1.5]]))
            tensor([0., 0.])
            >>> rough = TerrainGrid(grid.cfg.replace(roughness=0.04), seed=0)  # EP's noise, +-0.04 m
            >>> h = rough.height_at(torch.tensor([[1.0, 2.0], [3.0, 1.5]]))
            >>> bool((h.abs() <= 0.04).all()), bool((h != 0).any())
            (True, True)
        """
        self._check_xy(xy)
        if xy.numel() == 0:
            return self.height_map.new_zeros(xy.shape[:-1])
        if self.uses_hfield:
            return self._height_on_triangles(xy)
        sample_map, scale, bias, _ = self._lookup()
        # world xy -> grid_sample's [-1, 1] coordinates in one pass; sampling the
        # transposed map lets world (x, y) be grid_sample's (width, height) as they
        # come, with no column swap (measured ~2x cheaper at 256 envs x 132 points)
        norm = torch.addcmul(bias, xy.to(scale.dtype), scale)
        # zero padding: the cells past the grid are EP's flat border at 0 m, blended with
        # the border cells like any two neighbouring cells
        out = F.grid_sample(sample_map, norm.view(1, -1, 1, 2), mode="bilinear", padding_mode="zeros",
                            align_corners=True)
        return out.view(xy.shape[:-1])

    def _height_on_triangles(self, xy: torch.Tensor) -> torch.Tensor:
        """:meth:`height_at` on MuJoCo's height-field triangles (see there)."""
        cached = getattr(self, "_triangle_cache", None)
        if cached is None or cached[0] is not self.height_map:
            # one cell of EP's 0 m border around the map; further out, indices clamp onto it
            padded = F.pad(self.height_map, (1, 1, 1, 1))
            cached = (self.height_map, padded.reshape(-1), padded.shape[1], padded.shape[0] - 2, padded.shape[1] - 2)
            self._triangle_cache = cached
        _, flat, stride, H, W = cached
        cells = self._cell_coords(xy) + 1.0  # cell-centre units, 1 = the first map cell
        corner = cells.floor()
        i = corner[..., 0].clamp(0, H).long()
        j = corner[..., 1].clamp(0, W).long()
        u = (cells[..., 0] - i).clamp(0, 1)  # position in the cell along x, y
        v = (cells[..., 1] - j).clamp(0, 1)
        k = i * stride + j
        z00, z10, z01, z11 = flat[k], flat[k + stride], flat[k + 1], flat[k + stride + 1]
        # the triangle below the diagonal (u >= v) has corners 00, 10, 11; the other 00, 01, 11
        below = z00 + u * (z10 - z00) + v * (z11 - z10)
        above = z00 + v * (z01 - z00) + u * (z11 - z01)
        return torch.where(u >= v, below, above)

    def _lookup(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Derived look-up tensors, cached per height map (a moved grid gets its own).

        ``(sample_map, scale, bias, last_cell)``: the (1, 1, W, H) map and the affine map
        from world xy to its sampling grid (:meth:`height_at`), and the last cell index
        per axis (:meth:`edge_at`).
        """
        cached = getattr(self, "_lookup_cache", None)
        if cached is not None and cached[0] is self.height_map:
            return cached[1]
        H, W = self.height_map.shape
        cells = torch.tensor([max(H - 1, 1), max(W - 1, 1)], dtype=self.height_map.dtype, device=self.device)
        scale = 2.0 / (self.horizontal_scale * cells)
        bias = -self.map_origin.to(self.height_map.dtype) * scale - 1.0
        last_cell = torch.tensor([H - 1, W - 1], device=self.device)
        lookup = (self.height_map.t().contiguous()[None, None], scale, bias, last_cell)
        self._lookup_cache = (self.height_map, lookup)
        return lookup

    def edge_at(self, xy: torch.Tensor) -> torch.Tensor:
        """Edge mask at world points ``xy`` (..., 2): the cell that contains each point.

        Examples:
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=1, types=("flat",), weights=(1,)))
            >>> grid.edge_at(torch.tensor([5.0, 2.0]))
            tensor(False)
        """
        cells = self._cell_coords(xy).round_().long()
        cells = cells.clamp_(min=0).minimum(self._lookup()[3])  # per axis: (H - 1, W - 1)
        return self.edge_mask[cells[..., 0], cells[..., 1]]

    def tile_of(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(row, col) of the tile under world points ``xy`` (..., 2), clamped to the grid."""
        self._check_xy(xy)
        row = torch.floor(xy[..., 0] / self.cfg.tile_length).long().clamp(0, self.num_rows - 1)
        col = torch.floor(xy[..., 1] / self.cfg.tile_width).long().clamp(0, self.num_cols - 1)
        return row, col

    def to(self, device: torch.device | str) -> "TerrainGrid":
        """A copy whose tensors live on ``device`` (geometry arrays are shared)."""
        out = copy.copy(self)
        out._write_cache = {}
        for name in ("height_map", "edge_mask", "map_origin", "difficulty", "goals", "origins", "is_flat",
                     "roughness_heights"):
            setattr(out, name, getattr(self, name).to(device))
        return out

    # MuJoCo geometry ----------------------------------------------------------
    def _tile_index(self, rows, cols) -> tuple[np.ndarray, np.ndarray]:
        rows = np.asarray(rows.cpu() if isinstance(rows, torch.Tensor) else rows).astype(np.int64).reshape(-1)
        cols = np.asarray(cols.cpu() if isinstance(cols, torch.Tensor) else cols).astype(np.int64).reshape(-1)
        if rows.shape != cols.shape:
            raise ValueError(f"rows {rows.shape} and cols {cols.shape} must have the same length")
        if rows.size and (rows.min() < 0 or rows.max() >= self.num_rows):
            raise ValueError(f"rows must be in [0, {self.num_rows}), got {rows.min()}..{rows.max()}")
        if cols.size and (cols.min() < 0 or cols.max() >= self.num_cols):
            raise ValueError(f"cols must be in [0, {self.num_cols}), got {cols.min()}..{cols.max()}")
        return rows, cols

    def tile_geoms(self, rows, cols) -> dict[str, np.ndarray]:
        """The pool boxes of tiles ``(rows[i], cols[i])``, world frame.

        Returns:
            ``"pos"`` (n, P, 3) centres, ``"size"`` (n, P, 3) half sizes and
            ``"quat"`` (n, P, 4) orientations, float64. Slots a tile does not use
            hold tiny boxes parked far below the safety floor. With height fields
            (P = 1), the height-field geom's position (its ``z`` the field's lowest
            vertex) and MuJoCo's size of it.

        Examples:
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> grid.tile_geoms([0, 1], [2, 2])["pos"].shape == (2, grid.pool_size, 3)
            True
        """
        r, c = self._tile_index(rows, cols)
        if self.uses_hfield:  # the one height-field geom of each tile
            fields = self.tile_model_fields(r, c)
            return {"pos": fields["geom_pos"], "size": fields["geom_size"], "quat": fields["geom_quat"]}
        return {"pos": self._pool_pos[r, c], "size": self._pool_size[r, c], "quat": self._pool_quat[r, c]}

    def add_to_spec(self, spec: mujoco.MjSpec, row: int = 0, col: int = 0) -> list[str]:
        """Add tile ``(row, col)``'s P pool boxes and a safety floor to ``spec``'s world.

        Each box gets its own static body ``terrain_body_{i}`` (explicit inertial
        at the origin) and is named ``terrain_{i}``; the floor is the plane
        ``terrain_floor`` at ``cfg.safety_floor_z``. A model compiled from the spec
        moves a simulation to another tile with :meth:`write_tile_fields`.

        With height fields, the spec gets every tile's field (``terrain_hfield_{r}_{c}``,
        tile by tile, row-major: they must be the model's first height fields) and
        one geom ``terrain_0`` showing tile ``(row, col)``'s; a simulation moves by
        pointing it at another field. The paper grid's 400 fields (440 x 160
        vertices each with the 2 m ring) take ~113 MB, shared by all simulations.

        Returns:
            The pool geom names, in slot order.

        Examples:
            >>> import mujoco
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> spec = mujoco.MjSpec()
            >>> names = grid.add_to_spec(spec, row=1, col=0)
            >>> spec.compile().ngeom == grid.pool_size + 1
            True
        """
        if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
            raise ValueError(
                "spec.compiler.inertiafromgeom is TRUE: it would move the pool bodies' inertial"
                " frames with their boxes and make per-simulation tile moves invalid"
            )
        if self.uses_hfield:
            return self._add_hfields_to_spec(spec, row, col)
        geoms = self.tile_geoms([row], [col])
        names = []
        for i in range(self.pool_size):
            body = spec.worldbody.add_body(
                name=f"{POOL_BODY_PREFIX}{i}", pos=[0, 0, 0], quat=[1, 0, 0, 0],
                explicitinertial=True, mass=1.0, ipos=[0, 0, 0], iquat=[1, 0, 0, 0],
                inertia=[1.0, 1.0, 1.0],
            )
            name = f"{POOL_GEOM_PREFIX}{i}"
            body.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=geoms["size"][0, i],
                pos=geoms["pos"][0, i], quat=geoms["quat"][0, i], rgba=TERRAIN_RGBA,
            )
            names.append(name)
        spec.worldbody.add_geom(
            name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
            pos=[0, 0, self.cfg.safety_floor_z], rgba=(0.3, 0.3, 0.35, 1.0),
        )
        return names

    def _hfield_name(self, row: int, col: int) -> str:
        return f"{HFIELD_PREFIX}{row}_{col}"

    def _add_hfields_to_spec(self, spec: mujoco.MjSpec, row: int, col: int) -> list[str]:
        sx, sy = self._hfield_shape
        for r in range(self.num_rows):
            for c in range(self.num_cols):
                field = spec.add_hfield(name=self._hfield_name(r, c), nrow=sy, ncol=sx,
                                        size=self._hfield_size[r, c].tolist())
                field.userdata = self._hfield_userdata(r, c)
        body = spec.worldbody.add_body(
            name=f"{POOL_BODY_PREFIX}0", pos=[0, 0, 0], quat=[1, 0, 0, 0],
            explicitinertial=True, mass=1.0, ipos=[0, 0, 0], iquat=[1, 0, 0, 0], inertia=[1.0, 1.0, 1.0],
        )
        body.add_geom(name=f"{POOL_GEOM_PREFIX}0", type=mujoco.mjtGeom.mjGEOM_HFIELD,
                      hfieldname=self._hfield_name(row, col), pos=self._hfield_pos[row, col], rgba=TERRAIN_RGBA)
        spec.worldbody.add_geom(
            name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
            pos=[0, 0, self.cfg.safety_floor_z], rgba=(0.3, 0.3, 0.35, 1.0),
        )
        return [f"{POOL_GEOM_PREFIX}0"]

    def _add_catalogue_geoms(self, spec: mujoco.MjSpec, row: int, col: int) -> None:
        """Tile ``(row, col)``'s pool, for the catalogue model (:meth:`_all_tile_fields`)."""
        if self.uses_hfield:
            # the geom's bounds follow the field's size, not its data: a 2 x 2 stand-in
            # with the same size and range (flat or not) compiles to the same fields
            name = self._hfield_name(row, col)
            field = spec.add_hfield(name=name, nrow=2, ncol=2, size=self._hfield_size[row, col].tolist())
            field.userdata = [0.0, 0.0, 0.0, 1.0 if self._hfield_span[row, col] > 0 else 0.0]
            body = spec.worldbody.add_body(explicitinertial=True, mass=1.0, ipos=[0, 0, 0], iquat=[1, 0, 0, 0],
                                           inertia=[1.0, 1.0, 1.0])
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name, pos=self._hfield_pos[row, col])
            return
        for i in range(self.pool_size):
            body = spec.worldbody.add_body(
                explicitinertial=True, mass=1.0, ipos=[0, 0, 0], iquat=[1, 0, 0, 0],
                inertia=[1.0, 1.0, 1.0],
            )
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX, size=self._pool_size[row, col, i],
                pos=self._pool_pos[row, col, i], quat=self._pool_quat[row, col, i],
            )

    def _all_tile_fields(self) -> dict[str, np.ndarray]:
        """The model fields of every tile's pool, from compiled catalogue models.

        Copying what MuJoCo's compiler computes (rather than recomputing AABBs by
        hand) keeps the fields consistent with any compiler detail. The tiles
        are compiled in chunks of about ``_CATALOGUE_BODIES`` bodies: adding a
        body to an MjSpec costs time linear in its siblings, so one spec of a
        whole rough grid (tens of thousands of bodies) would take minutes.
        """
        if self._tile_fields is not None:
            return self._tile_fields
        rows, cols, P = self.num_rows, self.num_cols, self.pool_size
        tiles = [(r, c) for r in range(rows) for c in range(cols)]
        per_chunk = max(1, _CATALOGUE_BODIES // P)
        fields: dict[str, np.ndarray] = {}
        for start in range(0, len(tiles), per_chunk):
            chunk = tiles[start:start + per_chunk]
            spec = mujoco.MjSpec()
            for r, c in chunk:
                self._add_catalogue_geoms(spec, r, c)
            model = spec.compile()
            bodies = np.arange(1, model.nbody)
            if not (model.body_bvhnum[bodies] == 1).all():
                raise RuntimeError("a pool body has more than one bounding volume; expected one geom per body")
            values = {name: np.array(getattr(model, name)).reshape(len(chunk), P, -1) for name in TILE_GEOM_FIELDS}
            values["bvh_aabb"] = np.array(model.bvh_aabb[model.body_bvhadr[bodies]]).reshape(len(chunk), P, 6)
            if self.uses_hfield:  # the field's id in the env's model: tiles in row-major order
                values["geom_dataid"] = np.array([[r * cols + c] for r, c in chunk], np.int32)[..., None]
            for name, value in values.items():
                if name not in fields:
                    fields[name] = np.zeros((rows, cols, P, value.shape[-1]), value.dtype)
                rr, cc = zip(*chunk)
                fields[name][list(rr), list(cc)] = value
        for name in _SCALAR_GEOM_FIELDS:
            fields[name] = fields[name][..., 0]
        fields["geom_dataid"] = fields["geom_dataid"].astype(np.int32)
        self._tile_fields = fields
        return fields

    def tile_model_fields(self, rows, cols) -> dict[str, np.ndarray]:
        """Per-tile values of the model fields that place the pool boxes.

        Returns:
            For each name in :data:`TILE_FIELDS`, the values of tiles
            ``(rows[i], cols[i])``: ``geom_*`` (n, P, k)
            (``geom_rbound``, ``geom_sameframe`` and ``geom_dataid`` (n, P)) in pool-slot order,
            and ``bvh_aabb`` (n, P, 6), the one bounding
            volume of each pool body.

        Examples:
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> grid.tile_model_fields([1], [0])["bvh_aabb"].shape == (1, grid.pool_size, 6)
            True
        """
        r, c = self._tile_index(rows, cols)
        return {name: values[r, c] for name, values in self._all_tile_fields().items()}

    def pool_ids(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids and ``bvh_aabb`` rows of the pool in a model built by :meth:`add_to_spec`.

        Raises:
            ValueError: if the model lacks the pool or its bodies were changed so
                that a copied bounding volume would be invalid.
        """
        geom_ids, bvh_rows = [], []
        for i in range(self.pool_size):
            try:
                geom = model.geom(f"{POOL_GEOM_PREFIX}{i}")
                body = model.body(f"{POOL_BODY_PREFIX}{i}")
            except KeyError as err:
                raise ValueError(
                    f"model has no pool geom/body {i}: build it with TerrainGrid.add_to_spec"
                    f" (pool_size {self.pool_size})"
                ) from err
            b = body.id
            static_at_origin = (
                model.geom_bodyid[geom.id] == b and model.body_parentid[b] == 0
                and model.body_jntnum[b] == 0 and model.body_bvhnum[b] == 1
                and np.allclose(model.body_pos[b], 0) and np.allclose(model.body_ipos[b], 0)
                and np.allclose(model.body_quat[b], [1, 0, 0, 0])
                and np.allclose(model.body_iquat[b], [1, 0, 0, 0])
            )
            if not static_at_origin:
                raise ValueError(
                    f"pool body {POOL_BODY_PREFIX}{i} must be a jointless child of the world at the"
                    " origin with one geom and an inertial frame at the origin"
                )
            geom_ids.append(geom.id)
            bvh_rows.append(model.body_bvhadr[b])
        if self.uses_hfield:
            # the tile fields carry each tile's field id as add_to_spec numbers them
            last = (self.num_rows - 1, self.num_cols - 1)
            try:
                ids_in_order = (model.hfield(self._hfield_name(0, 0)).id == 0
                                and model.hfield(self._hfield_name(*last)).id == self.num_rows * self.num_cols - 1)
            except KeyError:
                ids_in_order = False
            if not ids_in_order or model.geom_type[geom_ids[0]] != mujoco.mjtGeom.mjGEOM_HFIELD:
                raise ValueError(
                    "model lacks this grid's height fields as its first ones, or its pool geom is not"
                    " a height field: build it with TerrainGrid.add_to_spec and add no height field before"
                )
        return np.asarray(geom_ids, np.int64), np.asarray(bvh_rows, np.int64)

    def write_tile_fields(self, sim, sim_ids, rows, cols) -> None:
        """Move simulations ``sim_ids`` of a :class:`~parkour_torchrl.sim.backends.SimBackend` to tiles ``(rows, cols)``.

        Writes the per-simulation ``geom_pos``, ``geom_quat``, ``geom_size``,
        ``geom_aabb``, ``geom_rbound``, ``geom_sameframe``, ``geom_dataid`` (with
        height fields: which tile's field the geom shows) and ``bvh_aabb`` of the
        pool, each through ``sim.model_field`` and only where the backend's simulator
        has the field (mujoco-warp has no ``bvh_aabb``). The backend's model must come
        from a spec that :meth:`add_to_spec` filled. Call it before the simulations'
        reset or forward; no ``set_const`` is needed (the pool bodies are static).

        The pool's ids (resolved by name, ~2 ms) and the tiles' values on the backend's
        device are cached per model, so that a reset pays only the scatter.

        Examples:
            >>> import mujoco
            >>> from parkour_torchrl.sim.backends import make_backend
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> spec = mujoco.MjSpec()
            >>> _ = grid.add_to_spec(spec)
            >>> sim = make_backend("mujoco_batch", spec.compile(), 2, per_env_fields=TILE_FIELDS, num_threads=1)
            >>> grid.write_tile_fields(sim, [1], [1], [0])
            >>> moved = sim.env_model(1).geom("terrain_0").pos
            >>> bool((moved == grid.tile_geoms([1], [0])["pos"][0, 0]).all())
            True
        """
        r, c = self._tile_index(rows, cols)
        device = sim.device
        sim_ids = torch.as_tensor(sim_ids, dtype=torch.long).reshape(-1).to(device)
        if sim_ids.numel() != len(r):
            raise ValueError(f"sim_ids ({sim_ids.numel()}) and rows/cols ({len(r)}) differ in length")
        if sim_ids.numel() == 0:
            return
        slots, values = self._tile_writes(sim)
        tiles = torch.as_tensor(r * self.num_cols + c, device=device)
        for name, (target, slot) in slots.items():
            target[sim_ids[:, None], slot[None, :]] = values[name][tiles]

    def _tile_writes(self, sim) -> tuple[dict, dict]:
        """Per backend: ``{field: (its per-sim tensor, pool slots)}`` and ``{field: (tiles, P, ...)}`` values."""
        cached = self._write_cache.get(id(sim))
        if cached is not None and cached[0] is sim:
            return cached[1], cached[2]
        geom_ids, bvh_rows = self.pool_ids(sim.model)
        device = sim.device
        fields = self._all_tile_fields()
        slots, values = {}, {}
        for name in TILE_FIELDS:
            if not sim.has_model_field(name):
                continue
            target = sim.model_field(name)
            ids = bvh_rows if name == "bvh_aabb" else geom_ids
            slots[name] = (target, torch.as_tensor(ids, device=device))
            tiles = fields[name].reshape(self.num_rows * self.num_cols, len(ids), *target.shape[2:])
            values[name] = torch.as_tensor(tiles, device=device).to(target.dtype)
        # keyed by id and holding the backend: a new backend never reuses a dead one's entry
        self._write_cache = {id(sim): (sim, slots, values)}
        return slots, values

    def __repr__(self) -> str:
        return (f"TerrainGrid(rows={self.num_rows}, cols={self.num_cols}, types={self.col_types},"
                f" pool_size={self.pool_size}, device={self.device})")


def _border_pieces(lo: np.ndarray, hi: np.ndarray, grid_hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The parts of the rectangle ``[lo, hi]`` (xy) outside the grid ``[0, grid_hi]``, as rectangles.

    Up to four, not overlapping: the strips before and past the grid along x at
    full height, then along y between them.
    """
    pieces = []
    if lo[0] < 0:
        pieces.append((np.array([lo[0], lo[1]]), np.array([0.0, hi[1]])))
    if hi[0] > grid_hi[0]:
        pieces.append((np.array([grid_hi[0], lo[1]]), np.array([hi[0], hi[1]])))
    x0, x1 = max(lo[0], 0.0), min(hi[0], grid_hi[0])
    if lo[1] < 0 and x1 > x0:
        pieces.append((np.array([x0, lo[1]]), np.array([x1, 0.0])))
    if hi[1] > grid_hi[1] and x1 > x0:
        pieces.append((np.array([x0, grid_hi[1]]), np.array([x1, hi[1]])))
    return pieces


def _edge_mask(height_map: torch.Tensor, threshold: float, dilation: int) -> torch.Tensor:
    """Cells on either side of an x-direction jump > threshold, dilated along x."""
    jump = (height_map[1:] - height_map[:-1]).abs() > threshold
    mask = torch.zeros_like(height_map, dtype=torch.bool)
    mask[:-1] |= jump
    mask[1:] |= jump
    if dilation > 0:
        # a max-pool along x is a binary dilation with a (2k+1) x 1 structure
        mask = F.max_pool2d(
            mask[None, None].float(), kernel_size=(2 * dilation + 1, 1), stride=1, padding=(dilation, 0)
        )[0, 0].bool()
    return mask


__all__ = ["TerrainGrid", "TILE_FIELDS", "POOL_GEOM_PREFIX", "POOL_BODY_PREFIX", "FLOOR_GEOM", "HFIELD_PREFIX",
           "NUM_GOALS"]
