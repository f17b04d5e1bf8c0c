"""The fixed evaluation course: one box on flat ground (the paper's 32 cm box test)."""

from __future__ import annotations

import numpy as np

from parkour_torchrl.terrain.config import TerrainConfig
from parkour_torchrl.terrain.geometry import NUM_GOALS
from parkour_torchrl.terrain.grid import TerrainGrid
from parkour_torchrl.terrain.tiles import TileLayout


class BoxCourse(TerrainGrid):
    """A 1 x 1 :class:`TerrainGrid` holding one box on flat ground.

    Attributes:
        box_extent: ``(x_min, x_max, y_min, y_max, top_z)`` of the box, world frame.
        box_height: the box height (m).
    """

    box_extent: tuple[float, float, float, float, float]
    box_height: float


def make_box_course(
    height: float = 0.32,
    box_length: float = 1.0,
    box_width: float = 1.6,
    approach: float = 2.5,
    course_length: float = 8.0,
    course_width: float = 4.0,
    horizontal_scale: float = 0.05,
) -> BoxCourse:
    """One box of ``height`` on flat ground, for the paper's real-world test: a 32 cm box to climb onto and dismount.

    The robot spawns 1 m from the course start facing +x; the box spans
    ``x`` in ``[approach, approach + box_length]``, centred in y. Goals: the start,
    the box top, then points beyond the box up to the final goal, so that a
    heading-following policy climbs on and dismounts on the far side.

    Args:
        height: box height (m), the paper's real test is 0.32 m.
        box_length: box size along x (m).
        box_width: box size along y (m).
        approach: distance from the course start to the box (m).
        course_length: course size along x (m).
        course_width: course size along y (m).
        horizontal_scale: height-map cell (m); box edges should be multiples.

    Examples:
        >>> course = make_box_course(0.32)
        >>> course.box_extent
        (2.5, 3.5, 1.2, 2.8, 0.32)
        >>> import torch
        >>> float(course.height_at(torch.tensor([3.0, 2.0])))
        0.3199999928474426
    """
    for name, value in (("height", height), ("box_length", box_length), ("box_width", box_width),
                        ("approach", approach), ("course_length", course_length),
                        ("course_width", course_width), ("horizontal_scale", horizontal_scale)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"make_box_course: {name} must be positive, got {value!r}")
    if approach <= 1.5 or approach + box_length + 1.5 > course_length:
        raise ValueError(
            f"make_box_course: the box (approach {approach}, box_length {box_length}) must leave 1.5 m"
            f" of ground before it and after it within course_length {course_length}"
        )
    if box_width >= course_width:
        raise ValueError(f"make_box_course: box_width {box_width} must be below course_width {course_width}")
    # only the tile size, cell size, edge and floor settings of cfg matter here
    cfg = TerrainConfig(
        num_rows=1, num_cols=1, types=("flat",), weights=(1.0,), tile_length=course_length,
        tile_width=course_width, horizontal_scale=horizontal_scale, platform_length=1.5,
        spawn_x=1.0, final_margin=0.5, type_configs={"flat": {"spacing": (0.1, 0.1)}},
    )
    ground_thickness = cfg.ground_thickness
    mid = course_width / 2
    x0, x1 = approach, approach + box_length
    y0, y1 = mid - box_width / 2, mid + box_width / 2
    beyond = np.linspace(x1 + 0.5, course_length - cfg.final_margin, NUM_GOALS - 2)
    goals_x = np.concatenate([[approach - 0.5, (x0 + x1) / 2], beyond])
    tile = TileLayout(
        "box", course_length, course_width,
        centers=[[course_length / 2, mid, -ground_thickness / 2],
                 [(x0 + x1) / 2, mid, (height - ground_thickness) / 2]],
        half_sizes=[[course_length / 2, course_width / 2, ground_thickness / 2],
                    [box_length / 2, box_width / 2, (height + ground_thickness) / 2]],
        rolls=[0.0, 0.0],
        goals_xy=np.stack([goals_x, np.full(NUM_GOALS, mid)], -1),
        spawn_xy=[1.0, mid], is_flat=False,
        params={"height": height, "extents": [(x0, x1, y0, y1)]},
    )
    course = BoxCourse.from_layouts(cfg, [[tile]])
    course.box_extent = (float(x0), float(x1), float(y0), float(y1), float(height))
    course.box_height = float(height)
    return course


__all__ = ["BoxCourse", "make_box_course"]
