"""One tile of parkour terrain as a list of boxes, and the builder terrain types draw it with.

A tile is described in its own frame: ``x`` in ``[0, tile_length]`` along the
course, ``y`` in ``[0, tile_width]``, ground at ``z = 0``. Everything is a box
(MuJoCo's cheapest static geom for contact and ray casts); the only rotation used
is a roll about ``x``, for the tilted stepping pads. :class:`TileBuilder` snaps every
``x``/``y`` boundary to the height-map cell size, as EP's height-field terrain is,
so that the height map of a tile is exact away from obstacle edges. The generators
of the types are their :class:`~parkour_torchrl.terrain.TerrainType`'s ``generate``
(:mod:`parkour_torchrl.terrain.builtin_types` for the built-in ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from parkour_torchrl.terrain.geometry import NUM_GOALS, TileGeometry, lerp


@dataclass
class TileLayout:
    """The geometry and goals of one tile, in the tile's own frame.

    Args:
        terrain_type: the tile's type (for display and bookkeeping).
        length: tile size along x (m).
        width: tile size along y (m).
        centers: (n, 3) box centres (m).
        half_sizes: (n, 3) box half sizes (m), all positive.
        rolls: (n,) rotation of each box about the x axis (rad).
        goals_xy: (8, 2) goals: start, 6 obstacle goals, final.
        spawn_xy: (2,) spawn point, on the start platform.
        is_flat: whether the tile is a flat "walking" tile (reward class).
        params: the figures drawn for this tile (heights, widths), for the record.

    Examples:
        >>> import numpy as np
        >>> tile = TileLayout.flat_ground(length=6.0, width=4.0)
        >>> tile.num_boxes, float(tile.tops().max())
        (1, 0.0)
    """

    terrain_type: str
    length: float
    width: float
    centers: np.ndarray
    half_sizes: np.ndarray
    rolls: np.ndarray
    goals_xy: np.ndarray
    spawn_xy: np.ndarray
    is_flat: bool = False
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.centers = np.asarray(self.centers, np.float64).reshape(-1, 3)
        self.half_sizes = np.asarray(self.half_sizes, np.float64).reshape(-1, 3)
        self.rolls = np.asarray(self.rolls, np.float64).reshape(-1)
        self.goals_xy = np.asarray(self.goals_xy, np.float64)
        self.spawn_xy = np.asarray(self.spawn_xy, np.float64).reshape(2)
        n = len(self.centers)
        if self.half_sizes.shape != (n, 3) or self.rolls.shape != (n,):
            raise ValueError(
                f"TileLayout: centers {self.centers.shape}, half_sizes {self.half_sizes.shape}"
                f" and rolls {self.rolls.shape} must describe the same number of boxes"
            )
        if n == 0 or (self.half_sizes <= 0).any():
            raise ValueError("TileLayout.half_sizes must be positive, with at least one box")
        if self.goals_xy.shape != (NUM_GOALS, 2):
            raise ValueError(f"TileLayout.goals_xy must have shape ({NUM_GOALS}, 2), got {self.goals_xy.shape}")

    @property
    def num_boxes(self) -> int:
        return len(self.centers)

    def quats(self) -> np.ndarray:
        """(n, 4) box orientations (w, x, y, z): rolls about x."""
        half = self.rolls / 2
        return np.stack([np.cos(half), np.sin(half), np.zeros_like(half), np.zeros_like(half)], -1)

    def box_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) min xy and (n, 2) max xy of each box, tilted boxes' full cross-section included."""
        c, s = np.abs(np.cos(self.rolls)), np.abs(np.sin(self.rolls))
        reach_y = self.half_sizes[:, 1] * c + self.half_sizes[:, 2] * s
        lo = np.stack([self.centers[:, 0] - self.half_sizes[:, 0], self.centers[:, 1] - reach_y], -1)
        hi = np.stack([self.centers[:, 0] + self.half_sizes[:, 0], self.centers[:, 1] + reach_y], -1)
        return lo, hi

    def footprint(self) -> tuple[np.ndarray, np.ndarray]:
        """(min xy, max xy) over all boxes, tilted boxes' full cross-section included."""
        lo, hi = self.box_bounds()
        return lo.min(0), hi.max(0)

    def tops(self) -> np.ndarray:
        """(n,) height of each box's top face centre."""
        return self.centers[:, 2] + self.half_sizes[:, 2] * np.cos(self.rolls)

    def rasterize(self, horizontal_scale: float) -> np.ndarray:
        """Ground height at the cell centres of the tile, (length/hs, width/hs).

        A cell's value is the highest surface of any box above its centre (the
        upper envelope of the box, side faces of tilted boxes included), so a
        vertical ray cast at a cell centre hits exactly this height.
        """
        nx = int(round(self.length / horizontal_scale))
        ny = int(round(self.width / horizontal_scale))
        xs = (np.arange(nx) + 0.5) * horizontal_scale
        ys = (np.arange(ny) + 0.5) * horizontal_scale
        heights = np.full((nx, ny), -np.inf)
        for center, half, roll in zip(self.centers, self.half_sizes, self.rolls):
            in_x = np.abs(xs - center[0]) < half[0]
            if not in_x.any():
                continue
            envelope = _upper_envelope(ys, center[1:], half[1:], roll)
            heights[in_x] = np.maximum(heights[in_x], envelope[None, :])
        return heights

    @classmethod
    def flat_ground(cls, length: float, width: float, thickness: float = 0.5) -> "TileLayout":
        """A tile of flat ground at ``z = 0`` with goals along its centre line."""
        goals_x = np.linspace(0.2 * length, length - 0.5, NUM_GOALS)
        goals = np.stack([goals_x, np.full(NUM_GOALS, width / 2)], -1)
        return cls(
            "flat", length, width,
            centers=[[length / 2, width / 2, -thickness / 2]],
            half_sizes=[[length / 2, width / 2, thickness / 2]],
            rolls=[0.0], goals_xy=goals, spawn_xy=[min(1.0, length / 4), width / 2], is_flat=True,
        )


def _upper_envelope(ys: np.ndarray, center_yz: np.ndarray, half_yz: np.ndarray, roll: float) -> np.ndarray:
    """Height of the top of a box's y-z cross-section (a rotated rectangle) at ``ys``.

    -inf outside the cross-section. The cross-section is convex, so its upper
    boundary is the highest of its edges above each ``y``.
    """
    c, s = math.cos(roll), math.sin(roll)
    axis_y = np.array([c, s]) * half_yz[0]
    axis_z = np.array([-s, c]) * half_yz[1]
    corners = [center_yz + a * axis_y + b * axis_z for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    out = np.full(ys.shape, -np.inf)
    for k in range(4):
        p, q = corners[k], corners[(k + 1) % 4]
        if abs(q[0] - p[0]) < 1e-12:
            continue
        lo, hi = min(p[0], q[0]), max(p[0], q[0])
        inside = (ys > lo) & (ys < hi)
        z = p[1] + (ys - p[0]) * (q[1] - p[1]) / (q[0] - p[0])
        out = np.where(inside, np.maximum(out, z), out)
    return out


class TileBuilder:
    """Collects the boxes of one tile, in cell units along x and y and metres in z.

    A :class:`~parkour_torchrl.terrain.TerrainType`'s ``generate`` receives one and returns
    :meth:`finish`. Cell ``i`` along x covers ``[i hs, (i + 1) hs]`` (``hs`` the grid's
    ``horizontal_scale``), so every box edge lies on a cell boundary and the height map
    is exact away from edges, as EP's height-field terrain is.

    Args:
        geometry: the tile's :class:`~parkour_torchrl.terrain.geometry.TileGeometry` (tile
            size, cell size, start platform, lateral offset, ground thickness, goal margin).
        rng: the tile's random generator; draw only from it.
        difficulty: the tile's difficulty in [0, 1].
        terrain_type: the type's name in the grid (the layout's ``terrain_type``).

    Attributes:
        nx, ny: cells along x and y; ``mid``: the centre line's cell along y;
        ``platform``: the start platform's length in cells; ``hs``: the cell size (m).

    Examples:
        >>> import numpy as np
        >>> from parkour_torchrl.terrain import TerrainConfig
        >>> tile = TileBuilder(TerrainConfig().tile_geometry, np.random.default_rng(0), 0.5, "sketch")
        >>> tile.ground(0, tile.nx, 0, tile.ny, -0.5)
        >>> tile.slab(60, 80, tile.mid - 10, tile.mid + 10, 0.3, -0.5)  # a 1 m box, 0.3 m high
        >>> layout = tile.finish([tile.start_goal()] + [(70 + 20 * k, tile.mid) for k in range(7)])
        >>> layout.num_boxes, round(float(layout.tops().max()), 3)
        (2, 0.3)
    """

    def __init__(self, geometry: TileGeometry, rng: np.random.Generator, difficulty: float, terrain_type: str = ""):
        self.geometry = geometry
        self.rng = rng
        self.difficulty = difficulty
        self.terrain_type = terrain_type
        self.hs = geometry.horizontal_scale
        self.nx = int(round(geometry.tile_length / self.hs))
        self.ny = int(round(geometry.tile_width / self.hs))
        self.mid = self.ny // 2
        self.platform = int(round(geometry.platform_length / self.hs))
        self.centers: list[list[float]] = []
        self.halves: list[list[float]] = []
        self.rolls: list[float] = []

    # random draws -----------------------------------------------------------
    def cells(self, metres: float) -> int:
        """``metres`` in whole cells (rounded)."""
        return int(round(metres / self.hs))

    def uniform(self, bounds: tuple[float, float]) -> float:
        """A draw from ``u[bounds]`` (m)."""
        return float(self.rng.uniform(bounds[0], bounds[1]))

    def uniform_cells(self, bounds: tuple[float, float], minimum: int = 1) -> int:
        """A draw from ``u[bounds]`` (m) in whole cells, at least ``minimum``."""
        return max(minimum, self.cells(self.uniform(bounds)))

    def ramp_range(self, low: tuple[float, float], high: tuple[float, float]) -> tuple[float, float]:
        """The range ``(low, high)`` at this difficulty, from its two bounds' ramps."""
        lo, hi = lerp(low, self.difficulty), lerp(high, self.difficulty)
        return (min(lo, hi), max(lo, hi))

    def lateral(self) -> int:
        """An offset (cells) from the centre line, ``u[-lateral_offset, lateral_offset]``."""
        return self.cells(self.uniform((-self.geometry.lateral_offset, self.geometry.lateral_offset)))

    # geometry ---------------------------------------------------------------
    def slab(self, x0: int, x1: int, y0: int, y1: int, top: float, bottom: float) -> None:
        """An axis-aligned box over cells [x0, x1) x [y0, y1) from bottom to top, clipped to the tile."""
        x0, x1 = max(0, x0), min(self.nx, x1)
        y0, y1 = max(0, y0), min(self.ny, y1)
        if x1 <= x0 or y1 <= y0 or top <= bottom:
            return
        hs = self.hs
        self.centers.append([(x0 + x1) * hs / 2, (y0 + y1) * hs / 2, (top + bottom) / 2])
        self.halves.append([(x1 - x0) * hs / 2, (y1 - y0) * hs / 2, (top - bottom) / 2])
        self.rolls.append(0.0)

    def ground(self, x0: int, x1: int, y0: int, y1: int, bottom: float) -> None:
        """Walkable ground at z = 0 over the cells (roughness is added later, to the whole tile)."""
        self.slab(x0, x1, y0, y1, 0.0, bottom)

    def tilted_slab(self, x0: int, x1: int, yc: int, top_center: float, incline: float, width: float,
                    thickness: float) -> None:
        """A slab ``width`` (m) wide over cells [x0, x1), tilted about x, centred on cell boundary ``yc``.

        Its top face passes through ``top_center`` at ``yc`` and rises by ``incline`` (m)
        from there to its +y edge (falls to its -y edge); ``thickness`` (m) is measured
        normal to the top face.
        """
        hs = self.hs
        half_w = width / 2
        roll = math.atan2(incline, half_w)
        normal = np.array([-math.sin(roll), math.cos(roll)])  # (y, z) of the top normal
        center_yz = np.array([yc * hs, top_center]) - normal * thickness / 2
        self.centers.append([(x0 + x1) * hs / 2, center_yz[0], center_yz[1]])
        self.halves.append([(x1 - x0) * hs / 2, math.hypot(half_w, incline), thickness / 2])
        self.rolls.append(roll)

    def finish(self, goals_cells: list[tuple[float, float]], params: dict | None = None,
               is_flat: bool = False) -> TileLayout:
        """The tile's :class:`TileLayout`: its boxes, ``goals_cells`` (8 (x, y) in cells) and the spawn point.

        Goals past ``tile_length - final_margin`` are pulled back to it; the spawn point is
        ``(spawn_x, centre line)``. ``params`` records the figures drawn; ``is_flat`` marks a
        flat "walking" tile (its reward class).
        """
        geometry, hs = self.geometry, self.hs
        goals = np.asarray(goals_cells, np.float64) * hs
        last = geometry.tile_length - geometry.final_margin
        goals[:, 0] = np.minimum(goals[:, 0], last)
        return TileLayout(
            self.terrain_type, geometry.tile_length, geometry.tile_width,
            centers=self.centers, half_sizes=self.halves, rolls=self.rolls, goals_xy=goals,
            spawn_xy=[geometry.spawn_x, self.mid * hs], is_flat=is_flat, params={} if params is None else params,
        )

    def start_goal(self) -> tuple[float, float]:
        """The first goal, on the start platform 0.5 m before its end (cells)."""
        return (self.platform - self.cells(0.5), self.mid)


__all__ = ["TileBuilder", "TileLayout"]
