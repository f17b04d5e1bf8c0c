"""The grid of parkour tiles: MuJoCo geometry per tile, height map, edge mask, goals.

All tiles share one world frame: tile ``(r, c)`` covers ``x`` in
``[r L, (r + 1) L]`` and ``y`` in ``[c W, (c + 1) W]``, so that spawn points,
goals and the height map agree. A simulation, however, carries only its own
tile and the ground around it: every static geom costs every substep (measured
below), so each tile is emitted as the same fixed-size pool of ``P`` boxes, which
a simulation's model fields are rewritten with when it moves to another tile
(:meth:`TerrainGrid.write_tile_fields`).

A pool holds the tile's own boxes, then its *ring*: every other box of the world
that comes within ``cfg.ring_width`` of the tile (its neighbours' ground, pits and
obstacles, whole) and, past the grid's sides, slabs of the flat border that
surrounds EP's terrain. In EP (``legged_gym/utils/terrain.py``, ``Terrain``) the
whole grid is one height field, so a robot near its tile's side scans and steps
onto the neighbouring tile; with the ring, what the height map (and so the
scandots) shows within ``ring_width`` of a tile is what that tile's simulation
holds. Reading the simulation's own geometry instead (the safety floor beside every
tile) would be as true and cost nothing, but would put a 3 m cliff at every tile
side that EP does not have. The ring's cost: a quarter more CPU time per substep
(below), and ``python -m parkour_torchrl.envs.benchmark --num-envs 256`` ran at 0.83
of the env steps/s and 1.17 of the CPU time without it (2026-12-15 07:37 UTC,
paired medians of 5 runs under other tenants' load).

Each pool box sits in its own static (jointless) body with an explicit inertial
frame at the world origin. Two facts make a per-simulation copy of a tile valid:
a body with one geom always has a one-node bounding-volume hierarchy (so its
topology never changes between tiles), and MuJoCo stores that node in the body's
*inertial* frame, which the explicit inertial pins to the world frame (with
inertia from the geoms it would follow the geom, and a copied ``bvh_aabb`` would
be wrong for the body's old ``body_ipos``). The compiler also marks an unrotated
geom as sharing its body's orientation (``geom_sameframe``), after which
kinematics ignores ``geom_quat``; that flag is therefore copied with the rest.
One body holding the whole pool would need the bounding-volume tree recomputed for
each tile's geometry, and measured slower anyway (20.5 against 17.1 us per
simulation substep, 2026-12-15, the setting below).

Measured (``python -m parkour_torchrl.terrain.benchmark``, 2026-12-15 07:14 UTC: 64
Go2 simulations of ``mujoco.batch`` standing on a gap tile, 2 threads of a 2-core
machine shared with other jobs, medians of 5 interleaved runs; CPU time per
simulation substep, which contention disturbs less than wall time): the tile's
pool of 35 boxes (its own 9 and its ring) 16.7 us, its own 9 boxes alone 13.1 us;
the same tile as one height field 19.6 us; every box of the default 10 x 10 grid in
each simulation 26.5 us; the pool with roughness (704 boxes) 333 us. Scandot ray
casts (64 x 132 rays) take 5.8 ms on the pool and 27 ms on the whole grid; the
torch height-map look-up the env uses instead takes 0.04 ms.
"""

from __future__ import annotations

import copy
from typing import Sequence

import mujoco
import numpy as np
import torch
import torch.nn.functional as F

from parkour_torchrl.terrain.config import NUM_GOALS, TerrainConfig
from parkour_torchrl.terrain.tiles import TileLayout, make_tile

POOL_GEOM_PREFIX = "terrain_"
POOL_BODY_PREFIX = "terrain_body_"
FLOOR_GEOM = "terrain_floor"
# Fields that place a pool geom; written together, they move a simulation to a tile.
# geom_sameframe matters: the compiler marks an unrotated geom as sharing its body's
# orientation, and kinematics then ignores geom_quat (a tilted pad moved into such
# a slot would lie flat).
TILE_GEOM_FIELDS: tuple[str, ...] = (
    "geom_pos", "geom_quat", "geom_size", "geom_aabb", "geom_rbound", "geom_sameframe",
)
_SCALAR_GEOM_FIELDS = ("geom_rbound", "geom_sameframe")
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
        self._build(cfg, layouts)

    @classmethod
    def from_layouts(cls, cfg: TerrainConfig, layouts: Sequence[Sequence[TileLayout]]) -> "TerrainGrid":
        """A grid of tiles of the caller's (a fixed course, a custom obstacle).

        Args:
            cfg: gives the tile size, cell size, edge-mask and floor settings;
                its ``num_rows``/``num_cols``/types are ignored.
            layouts: ``layouts[r][c]`` is tile ``(r, c)``, in its own frame.

        Examples:
            >>> cfg = TerrainConfig(tile_length=6.0, types=("flat",), weights=(1,), flat_spacing=(0.5, 0.5))
            >>> grid = TerrainGrid.from_layouts(cfg, [[TileLayout.flat_ground(6.0, 4.0)]])
            >>> grid.pool_size  # its ground slab, and on each of its four sides EP's flat border
            5
        """
        grid = cls.__new__(cls)
        grid.seed = None
        grid._build(cfg, layouts)
        return grid

    # construction -------------------------------------------------------------
    def _build(self, cfg: TerrainConfig, layouts: Sequence[Sequence[TileLayout]]) -> None:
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
        self.num_rows, self.num_cols = rows, cols
        self.layouts = tuple(tuple(row) for row in layouts)
        self.col_types = tuple(tile.terrain_type for tile in self.layouts[0])
        hs = cfg.horizontal_scale
        self.horizontal_scale = hs
        nx, ny = int(round(cfg.tile_length / hs)), int(round(cfg.tile_width / hs))

        height = np.empty((rows * nx, cols * ny), np.float64)
        for r in range(rows):
            for c in range(cols):
                tile_heights = self.layouts[r][c].rasterize(hs)
                # cells no box covers see the safety floor, as a ray would
                tile_heights[~np.isfinite(tile_heights)] = cfg.safety_floor_z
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

        self._build_pool(offsets)
        self._tile_fields: dict[str, np.ndarray] | None = None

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
        """Ground height at world points ``xy`` (..., 2), bilinear between cell centres.

        Exact wherever the four surrounding cell centres lie on one flat or
        tilted face; within one cell of an edge it blends the two sides. Off the
        grid lies EP's flat border (``legged_gym/utils/terrain.py``, ``Terrain``:
        ``border_size`` of ground at 0 m around the tiles): points there read 0 m,
        as the ring slabs of the simulations at the grid's sides hold.

        Examples:
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=1, types=("flat",), weights=(1,)))
            >>> grid.height_at(torch.tensor([[1.0, 2.0], [3.0, 1.5]]))
            tensor([0., 0.])
        """
        self._check_xy(xy)
        if xy.numel() == 0:
            return self.height_map.new_zeros(xy.shape[:-1])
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
        for name in ("height_map", "edge_mask", "map_origin", "difficulty", "goals", "origins", "is_flat"):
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
            hold tiny boxes parked far below the safety floor.

        Examples:
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> grid.tile_geoms([0, 1], [2, 2])["pos"].shape == (2, grid.pool_size, 3)
            True
        """
        r, c = self._tile_index(rows, cols)
        return {"pos": self._pool_pos[r, c], "size": self._pool_size[r, c], "quat": self._pool_quat[r, c]}

    def add_to_spec(self, spec: mujoco.MjSpec, row: int = 0, col: int = 0) -> list[str]:
        """Add tile ``(row, col)``'s P pool boxes and a safety floor to ``spec``'s world.

        Each box gets its own static body ``terrain_body_{i}`` (explicit inertial
        at the origin) and is named ``terrain_{i}``; the floor is the plane
        ``terrain_floor`` at ``cfg.safety_floor_z``. A model compiled from the spec
        moves a simulation to another tile with :meth:`write_tile_fields`.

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
                for i in range(P):
                    body = spec.worldbody.add_body(
                        explicitinertial=True, mass=1.0, ipos=[0, 0, 0], iquat=[1, 0, 0, 0],
                        inertia=[1.0, 1.0, 1.0],
                    )
                    body.add_geom(
                        type=mujoco.mjtGeom.mjGEOM_BOX, size=self._pool_size[r, c, i],
                        pos=self._pool_pos[r, c, i], quat=self._pool_quat[r, c, i],
                    )
            model = spec.compile()
            bodies = np.arange(1, model.nbody)
            if not (model.body_bvhnum[bodies] == 1).all():
                raise RuntimeError("a pool body has more than one bounding volume; expected one geom per body")
            values = {name: np.array(getattr(model, name)).reshape(len(chunk), P, -1) for name in TILE_GEOM_FIELDS}
            values["bvh_aabb"] = np.array(model.bvh_aabb[model.body_bvhadr[bodies]]).reshape(len(chunk), P, 6)
            for name, value in values.items():
                if name not in fields:
                    fields[name] = np.zeros((rows, cols, P, value.shape[-1]), value.dtype)
                rr, cc = zip(*chunk)
                fields[name][list(rr), list(cc)] = value
        for name in _SCALAR_GEOM_FIELDS:
            fields[name] = fields[name][..., 0]
        self._tile_fields = fields
        return fields

    def tile_model_fields(self, rows, cols) -> dict[str, np.ndarray]:
        """Per-tile values of the model fields that place the pool boxes.

        Returns:
            For each name in :data:`TILE_FIELDS`, the values of tiles
            ``(rows[i], cols[i])``: ``geom_*`` (n, P, k)
            (``geom_rbound`` and ``geom_sameframe`` (n, P)) in pool-slot order,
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
        return np.asarray(geom_ids, np.int64), np.asarray(bvh_rows, np.int64)

    def write_tile_fields(self, batch, sim_ids, rows, cols) -> None:
        """Move simulations ``sim_ids`` of a ``mujoco.batch.Batch`` to tiles ``(rows, cols)``.

        Writes the per-simulation ``geom_pos``, ``geom_quat``, ``geom_size``,
        ``geom_aabb``, ``geom_rbound``, ``geom_sameframe`` and ``bvh_aabb`` of the
        pool (expanding them on first use). The batch's model must come from a spec that
        :meth:`add_to_spec` filled. Call it before the simulations' reset or
        forward; no ``set_const`` is needed (the pool bodies are static).

        Examples:
            >>> import mujoco
            >>> from mujoco import batch as mjb
            >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6))
            >>> spec = mujoco.MjSpec()
            >>> _ = grid.add_to_spec(spec)
            >>> sims = mjb.Batch(spec.compile(), nsim=2, nthread=1)
            >>> grid.write_tile_fields(sims, [1], [1], [0])
            >>> moved = sims.get_model(1).geom("terrain_0").pos
            >>> bool((moved == grid.tile_geoms([1], [0])["pos"][0, 0]).all())
            True
        """
        sim_ids = np.asarray(sim_ids.cpu() if isinstance(sim_ids, torch.Tensor) else sim_ids,
                             np.int64).reshape(-1)
        fields = self.tile_model_fields(rows, cols)
        if len(sim_ids) != len(fields["geom_pos"]):
            raise ValueError(f"sim_ids ({len(sim_ids)}) and rows/cols ({len(fields['geom_pos'])}) differ in length")
        if sim_ids.size == 0:
            return
        geom_ids, bvh_rows = self.pool_ids(batch.model)
        for name in TILE_GEOM_FIELDS:
            batch.expand(name)[sim_ids[:, None], geom_ids[None, :]] = fields[name]
        batch.expand("bvh_aabb")[sim_ids[:, None], bvh_rows[None, :]] = fields["bvh_aabb"]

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


__all__ = ["TerrainGrid", "TILE_FIELDS", "POOL_GEOM_PREFIX", "POOL_BODY_PREFIX", "FLOOR_GEOM", "NUM_GOALS"]
