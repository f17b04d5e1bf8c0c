import numpy as np
import pytest
import torch
from tests.terrain.terrain_helpers import compile_tile, ray_heights

from parkour_torchrl.terrain import make_box_course


def test_box_course_extent_matches_its_geometry():
    course = make_box_course(height=0.32)
    x0, x1, y0, y1, top = course.box_extent
    assert top == pytest.approx(0.32) and course.box_height == pytest.approx(0.32)
    assert (course.num_rows, course.num_cols, course.col_types) == (1, 1, ("box",))
    model = compile_tile(course, 0, 0)
    eps = 0.01
    inside = [[x0 + eps, y0 + eps], [x1 - eps, y1 - eps], [(x0 + x1) / 2, (y0 + y1) / 2]]
    outside = [[x0 - eps, (y0 + y1) / 2], [x1 + eps, (y0 + y1) / 2], [(x0 + x1) / 2, y0 - eps],
               [(x0 + x1) / 2, y1 + eps]]
    np.testing.assert_allclose(ray_heights(model, inside)[0], 0.32, atol=1e-9)
    np.testing.assert_allclose(ray_heights(model, outside)[0], 0.0, atol=1e-9)
    # the only obstacle: flat ground everywhere else
    np.testing.assert_allclose(course.height_map.unique().numpy(), [0.0, 0.32], atol=1e-6)


def test_box_course_goals_climb_on_and_go_beyond():
    course = make_box_course(height=0.4, box_length=1.2)
    x0, x1, _, _, _ = course.box_extent
    goals = course.goals[0, 0]
    assert goals.shape == (8, 3)
    assert float(goals[0, 0]) < x0 and float(goals[1, 2]) == pytest.approx(0.4)
    assert (goals[2:, 0] > x1).all() and (goals[2:, 2] == 0).all()
    assert float(course.origins[0, 0, 0]) < x0
    assert course.edge_at(torch.tensor([[x0, 2.0], [x1, 2.0]])).all()


@pytest.mark.parametrize("kwargs, field", [({"height": -0.1}, "height"), ({"box_width": 5.0}, "box_width"),
                                           ({"approach": 7.0}, "approach")])
def test_box_course_checks_arguments(kwargs, field):
    with pytest.raises(ValueError, match=field):
        make_box_course(**kwargs)
