"""The pool: each tile's MuJoCo geometry, and the writes that move a simulation to a tile.

A simulation's model holds one tile at a time, as the same fixed-size pool of ``P``
slots for every tile: :class:`BoxPool` (the tile's boxes, then its ring, each box in
its own static body) or, on rough ground, :class:`HFieldPool` (one height-field geom
over every tile's field). :class:`TilePool` compiles every tile's placement fields once
(:data:`TILE_FIELDS`) and scatters them into a :class:`~parkour_torchrl.sim.backends.SimBackend`'s
per-simulation model. :class:`~parkour_torchrl.terrain.TerrainGrid` builds the pool and
is its public face (``grid.add_to_spec``, ``grid.write_tile_fields``); why a pool and a
ring: ``docs/design.md`` (terrain).
"""

from __future__ import annotations

import copy
from typing import Sequence

import mujoco
import numpy as np
import torch

from parkour_torchrl.terrain.config import TerrainConfig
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
# a static body at the origin: its inertial frame never moves with the geom it carries
_STATIC_BODY = dict(explicitinertial=True, mass=1.0, ipos=[0, 0, 0], iquat=[1, 0, 0, 0], inertia=[1.0, 1.0, 1.0])


def hfield_name(row: int, col: int) -> str:
    """The name of tile ``(row, col)``'s height field in a model built by :meth:`HFieldPool.add_to_spec`."""
    return f"{HFIELD_PREFIX}{row}_{col}"


class TilePool:
    """What every pool shares: the spec it fills, its compiled tile fields, the per-simulation writes.

    A subclass sets :attr:`pool_size` and adds one tile's slots to a spec, for the
    env's model (:meth:`_add_pool`) and for the catalogue models that the fields are
    copied from (:meth:`_add_catalogue_geoms`).

    Args:
        cfg: the grid's configuration (its safety floor).
        num_rows, num_cols: the grid's size.
    """

    pool_size: int

    def __init__(self, cfg: TerrainConfig, num_rows: int, num_cols: int) -> None:
        self.cfg = cfg
        self.num_rows, self.num_cols = num_rows, num_cols
        self._tile_fields: dict[str, np.ndarray] | None = None
        self._write_cache: dict = {}  # see _tile_writes

    def tile_index(self, rows, cols) -> tuple[np.ndarray, np.ndarray]:
        """``rows`` and ``cols`` (sequences or tensors) as int64 arrays, checked to lie on the grid."""
        rows = np.asarray(rows.cpu() if isinstance(rows, torch.Tensor) else rows).astype(np.int64).reshape(-1)
        cols = np.asarray(cols.cpu() if isinstance(cols, torch.Tensor) else cols).astype(np.int64).reshape(-1)
        if rows.shape != cols.shape:
            raise ValueError(f"rows {rows.shape} and cols {cols.shape} must have the same length")
        if rows.size and (rows.min() < 0 or rows.max() >= self.num_rows):
            raise ValueError(f"rows must be in [0, {self.num_rows}), got {rows.min()}..{rows.max()}")
        if cols.size and (cols.min() < 0 or cols.max() >= self.num_cols):
            raise ValueError(f"cols must be in [0, {self.num_cols}), got {cols.min()}..{cols.max()}")
        return rows, cols

    def without_cache(self) -> "TilePool":
        """A shallow copy that starts with no per-backend writes (for a grid moved to a device)."""
        out = copy.copy(self)
        out._write_cache = {}
        return out

    # the spec -----------------------------------------------------------------
    def add_to_spec(self, spec: mujoco.MjSpec, row: int = 0, col: int = 0) -> list[str]:
        """Tile ``(row, col)``'s pool and the safety floor (see :meth:`TerrainGrid.add_to_spec`)."""
        if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
            raise ValueError(
                "spec.compiler.inertiafromgeom is TRUE: it would move the pool bodies' inertial"
                " frames with their boxes and make per-simulation tile moves invalid"
            )
        names = self._add_pool(spec, row, col)
        spec.worldbody.add_geom(
            name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
            pos=[0, 0, self.cfg.safety_floor_z], rgba=(0.3, 0.3, 0.35, 1.0),
        )
        return names

    def _add_pool(self, spec: mujoco.MjSpec, row: int, col: int) -> list[str]:
        raise NotImplementedError

    def _add_catalogue_geoms(self, spec: mujoco.MjSpec, row: int, col: int) -> None:
        """Tile ``(row, col)``'s pool, for the catalogue model (:meth:`_all_tile_fields`)."""
        raise NotImplementedError

    def _catalogue_values(self, chunk: list[tuple[int, int]], values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A pool's own corrections to the fields compiled for the tiles ``chunk``."""
        return values

    def _check_model(self, model: mujoco.MjModel, geom_ids: np.ndarray) -> None:
        """Raise ``ValueError`` if ``model`` lacks what this pool's tile fields point into."""

    # the tile fields ----------------------------------------------------------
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
            values = self._catalogue_values(chunk, values)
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
        """Per-tile values of :data:`TILE_FIELDS` (see :meth:`TerrainGrid.tile_model_fields`)."""
        r, c = self.tile_index(rows, cols)
        return {name: values[r, c] for name, values in self._all_tile_fields().items()}

    # the simulations ----------------------------------------------------------
    def pool_ids(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids and ``bvh_aabb`` rows of the pool in ``model`` (see :meth:`TerrainGrid.pool_ids`)."""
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
        geom_ids = np.asarray(geom_ids, np.int64)
        self._check_model(model, geom_ids)
        return geom_ids, np.asarray(bvh_rows, np.int64)

    def write_tile_fields(self, sim, sim_ids, rows, cols) -> None:
        """Move simulations ``sim_ids`` of ``sim`` to tiles ``(rows, cols)`` (see :meth:`TerrainGrid.write_tile_fields`)."""
        r, c = self.tile_index(rows, cols)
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


class BoxPool(TilePool):
    """Each tile's pool of boxes: its own, then its ring, then parked slots.

    The ring (``cfg.ring_width``) is every other tile's box that comes within
    ``ring_width`` of the tile, taken whole, and past the grid's sides slabs of
    EP's flat border (``height_at`` reads 0 m there too): so the world a
    simulation holds is the height map's world within that distance. Whole
    boxes rather than boxes clipped to the ring: what costs is the number of
    boxes (each its own body), not their size, and a whole box is true further
    out as well.

    Args:
        cfg: the grid's configuration (tile size, ring, floor, ground thickness).
        layouts: ``layouts[r][c]`` is tile ``(r, c)``, in its own frame.
        offsets: (rows, cols, 2) world xy of each tile's corner.

    Examples:
        >>> from parkour_torchrl.terrain import TerrainConfig, TileLayout
        >>> cfg = TerrainConfig(tile_length=6.0, types=("flat",), weights=(1,),
        ...                     type_configs={"flat": {"spacing": (0.5, 0.5)}})
        >>> pool = BoxPool(cfg, [[TileLayout.flat_ground(6.0, 4.0)]], np.zeros((1, 1, 2)))
        >>> pool.pool_size, pool.tile_geoms([0], [0])["pos"].shape  # the slab, and EP's border on four sides
        (5, (1, 5, 3))
    """

    def __init__(self, cfg: TerrainConfig, layouts: Sequence[Sequence[TileLayout]], offsets: np.ndarray) -> None:
        rows, cols = len(layouts), len(layouts[0])
        super().__init__(cfg, rows, cols)
        L, W, ring = cfg.tile_length, cfg.tile_width, cfg.ring_width
        centers, halves, quats, lows, highs, owner = [], [], [], [], [], []
        for r in range(rows):
            for c in range(cols):
                tile = layouts[r][c]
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
        self._pos, self._size, self._quat = pos, size, quat

    def tile_geoms(self, rows, cols) -> dict[str, np.ndarray]:
        """The pool boxes of tiles ``(rows[i], cols[i])`` (see :meth:`TerrainGrid.tile_geoms`)."""
        r, c = self.tile_index(rows, cols)
        return {"pos": self._pos[r, c], "size": self._size[r, c], "quat": self._quat[r, c]}

    def _add_pool(self, spec: mujoco.MjSpec, row: int, col: int) -> list[str]:
        geoms = self.tile_geoms([row], [col])
        names = []
        for i in range(self.pool_size):
            body = spec.worldbody.add_body(name=f"{POOL_BODY_PREFIX}{i}", pos=[0, 0, 0], quat=[1, 0, 0, 0],
                                           **_STATIC_BODY)
            name = f"{POOL_GEOM_PREFIX}{i}"
            body.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=geoms["size"][0, i],
                pos=geoms["pos"][0, i], quat=geoms["quat"][0, i], rgba=TERRAIN_RGBA,
            )
            names.append(name)
        return names

    def _add_catalogue_geoms(self, spec: mujoco.MjSpec, row: int, col: int) -> None:
        for i in range(self.pool_size):
            body = spec.worldbody.add_body(**_STATIC_BODY)
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=self._size[row, col, i],
                          pos=self._pos[row, col, i], quat=self._quat[row, col, i])


class HFieldPool(TilePool):
    """Each tile's height field: the height map over the tile and its ring (a pool of one geom).

    The vertices are the map's cell centres from ``ring`` cells before the tile
    to ``ring`` cells past it on every side, ``ring = ceil(ring_width / hs)``; off
    the grid they are EP's flat border at 0 m, as :meth:`TerrainGrid.height_at` reads.
    MuJoCo scales a height field's data to [0, 1] and puts it between the geom's
    ``z`` and ``z + size[2]``, so each field gets its window's lowest height as
    the geom's ``z`` and its range as ``size[2]``; ``size[3]``, the solid base
    below the lowest vertex, is ``ground_thickness``.

    Args:
        cfg: the grid's configuration (tile size, cell size, ring, ground thickness).
        height_map: (rows * nx, cols * ny) the grid's height map at cell centres.
        num_rows, num_cols: the grid's size.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.terrain import TerrainConfig
        >>> cfg = TerrainConfig(tile_length=6.0, types=("flat",), weights=(1,), geometry="hfield",
        ...                     type_configs={"flat": {"spacing": (0.5, 0.5)}})
        >>> cells = round(6.0 / cfg.horizontal_scale), round(4.0 / cfg.horizontal_scale)
        >>> pool = HFieldPool(cfg, torch.zeros(cells), 1, 1)  # one flat tile
        >>> pool.pool_size, pool.tile_model_fields([0], [0])["geom_dataid"].tolist()
        (1, [[0]])
    """

    pool_size = 1

    def __init__(self, cfg: TerrainConfig, height_map: torch.Tensor, num_rows: int, num_cols: int) -> None:
        super().__init__(cfg, num_rows, num_cols)
        hs = cfg.horizontal_scale
        ring = int(np.ceil(cfg.ring_width / hs - 1e-9))
        nx, ny = int(round(cfg.tile_length / hs)), int(round(cfg.tile_width / hs))
        self._ring = ring
        self._shape = (nx + 2 * ring, ny + 2 * ring)  # vertices along x, y
        if min(self._shape) < 2:
            raise ValueError("a height-field tile needs at least 2 x 2 cells with its ring;"
                             f" got {self._shape} (tile_length, tile_width, ring_width)")
        self._padded = np.pad(height_map.numpy().astype(np.float64), ring)
        rows, cols = num_rows, num_cols
        low = np.empty((rows, cols))
        span = np.empty((rows, cols))
        for r in range(rows):
            for c in range(cols):
                window = self._window(r, c)
                low[r, c], span[r, c] = window.min(), window.max() - window.min()
        self._low, self._span = low, span
        pos = np.zeros((rows, cols, 3))
        pos[..., 0] = (np.arange(rows)[:, None] + 0.5) * cfg.tile_length
        pos[..., 1] = (np.arange(cols)[None, :] + 0.5) * cfg.tile_width
        pos[..., 2] = low
        self._pos = pos
        sx, sy = self._shape
        self._size = np.stack(np.broadcast_arrays(
            (sx - 1) * hs / 2, (sy - 1) * hs / 2, np.maximum(span, 1e-4), cfg.ground_thickness), -1)

    def _window(self, row: int, col: int) -> np.ndarray:
        """(vertices along x, along y) heights of tile ``(row, col)``'s height field."""
        sx, sy = self._shape
        nx, ny = sx - 2 * self._ring, sy - 2 * self._ring
        return self._padded[row * nx:row * nx + sx, col * ny:col * ny + sy]

    def _userdata(self, row: int, col: int) -> np.ndarray:
        """Tile ``(row, col)``'s field as MuJoCo stores it: rows along y, scaled to [0, 1]."""
        window = self._window(row, col)
        span = self._span[row, col]
        scaled = (window - self._low[row, col]) / span if span > 0 else np.zeros_like(window)
        return np.ascontiguousarray(scaled.T, dtype=np.float32).ravel()

    def tile_geoms(self, rows, cols) -> dict[str, np.ndarray]:
        """The height-field geom of tiles ``(rows[i], cols[i])`` (see :meth:`TerrainGrid.tile_geoms`)."""
        fields = self.tile_model_fields(rows, cols)
        return {"pos": fields["geom_pos"], "size": fields["geom_size"], "quat": fields["geom_quat"]}

    def _add_pool(self, spec: mujoco.MjSpec, row: int, col: int) -> list[str]:
        sx, sy = self._shape
        for r in range(self.num_rows):
            for c in range(self.num_cols):
                field = spec.add_hfield(name=hfield_name(r, c), nrow=sy, ncol=sx, size=self._size[r, c].tolist())
                field.userdata = self._userdata(r, c)
        body = spec.worldbody.add_body(name=f"{POOL_BODY_PREFIX}0", pos=[0, 0, 0], quat=[1, 0, 0, 0], **_STATIC_BODY)
        body.add_geom(name=f"{POOL_GEOM_PREFIX}0", type=mujoco.mjtGeom.mjGEOM_HFIELD,
                      hfieldname=hfield_name(row, col), pos=self._pos[row, col], rgba=TERRAIN_RGBA)
        return [f"{POOL_GEOM_PREFIX}0"]

    def _add_catalogue_geoms(self, spec: mujoco.MjSpec, row: int, col: int) -> None:
        # the geom's bounds follow the field's size, not its data: a 2 x 2 stand-in
        # with the same size and range (flat or not) compiles to the same fields
        name = hfield_name(row, col)
        field = spec.add_hfield(name=name, nrow=2, ncol=2, size=self._size[row, col].tolist())
        field.userdata = [0.0, 0.0, 0.0, 1.0 if self._span[row, col] > 0 else 0.0]
        body = spec.worldbody.add_body(**_STATIC_BODY)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name, pos=self._pos[row, col])

    def _catalogue_values(self, chunk: list[tuple[int, int]], values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        # the field's id in the env's model: add_to_spec adds the tiles' fields in row-major order
        values["geom_dataid"] = np.array([[r * self.num_cols + c] for r, c in chunk], np.int32)[..., None]
        return values

    def _check_model(self, model: mujoco.MjModel, geom_ids: np.ndarray) -> None:
        last = (self.num_rows - 1, self.num_cols - 1)
        try:
            ids_in_order = (model.hfield(hfield_name(0, 0)).id == 0
                            and model.hfield(hfield_name(*last)).id == self.num_rows * self.num_cols - 1)
        except KeyError:
            ids_in_order = False
        if not ids_in_order or model.geom_type[geom_ids[0]] != mujoco.mjtGeom.mjGEOM_HFIELD:
            raise ValueError(
                "model lacks this grid's height fields as its first ones, or its pool geom is not"
                " a height field: build it with TerrainGrid.add_to_spec and add no height field before"
            )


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


__all__ = ["TilePool", "BoxPool", "HFieldPool", "TILE_FIELDS", "TILE_GEOM_FIELDS", "POOL_GEOM_PREFIX",
           "POOL_BODY_PREFIX", "FLOOR_GEOM", "HFIELD_PREFIX", "hfield_name"]
