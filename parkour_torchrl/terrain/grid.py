"""The grid of parkour tiles: height map, edge mask, goals and spawn points, batched look-ups.

All tiles share one world frame: tile ``(r, c)`` covers ``x`` in
``[r L, (r + 1) L]`` and ``y`` in ``[c W, (c + 1) W]``, so that spawn points,
goals and the height map agree. :class:`TerrainGrid` draws the tiles, rasterises
them into one height map and answers torch look-ups on it (:meth:`TerrainGrid.height_at`,
:meth:`TerrainGrid.edge_at`, :meth:`TerrainGrid.tile_of`); the MuJoCo side, each
simulation's tile as a fixed pool of geoms and the writes that move it to another
tile, is :mod:`parkour_torchrl.terrain.pool`, reached through the grid
(:meth:`TerrainGrid.add_to_spec`, :meth:`TerrainGrid.write_tile_fields`).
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
from parkour_torchrl.terrain.pool import BoxPool, HFieldPool, TilePool
from parkour_torchrl.terrain.tiles import TileLayout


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
        pool: the MuJoCo side (a :class:`~parkour_torchrl.terrain.pool.BoxPool`, or
            with ``cfg.uses_hfield`` a :class:`~parkour_torchrl.terrain.pool.HFieldPool`).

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

        # the MuJoCo side: each simulation's tile as a fixed pool of geoms
        self.pool: TilePool = (HFieldPool(cfg, self.height_map, rows, cols) if self.uses_hfield
                               else BoxPool(cfg, self.layouts, offsets))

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
        out.pool = self.pool.without_cache()
        for name in ("height_map", "edge_mask", "map_origin", "difficulty", "goals", "origins", "is_flat",
                     "roughness_heights"):
            setattr(out, name, getattr(self, name).to(device))
        return out

    # MuJoCo geometry: the pool (parkour_torchrl.terrain.pool) -----------------
    @property
    def pool_size(self) -> int:
        """P, the number of geoms every tile emits (boxes: its own, its ring, parked slots; height field: 1)."""
        return self.pool.pool_size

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
        return self.pool.tile_geoms(rows, cols)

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
        return self.pool.add_to_spec(spec, row, col)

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
        return self.pool.tile_model_fields(rows, cols)

    def pool_ids(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids and ``bvh_aabb`` rows of the pool in a model built by :meth:`add_to_spec`.

        Raises:
            ValueError: if the model lacks the pool or its bodies were changed so
                that a copied bounding volume would be invalid.
        """
        return self.pool.pool_ids(model)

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
            >>> from parkour_torchrl.terrain import TILE_FIELDS
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> spec = mujoco.MjSpec()
            >>> _ = grid.add_to_spec(spec)
            >>> sim = make_backend("mujoco_batch", spec.compile(), 2, per_env_fields=TILE_FIELDS, num_threads=1)
            >>> grid.write_tile_fields(sim, [1], [1], [0])
            >>> moved = sim.env_model(1).geom("terrain_0").pos
            >>> bool((moved == grid.tile_geoms([1], [0])["pos"][0, 0]).all())
            True
        """
        self.pool.write_tile_fields(sim, sim_ids, rows, cols)

    def __repr__(self) -> str:
        return (f"TerrainGrid(rows={self.num_rows}, cols={self.num_cols}, types={self.col_types},"
                f" pool_size={self.pool_size}, device={self.device})")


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


__all__ = ["TerrainGrid"]
