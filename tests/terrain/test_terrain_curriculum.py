import pytest
import torch

from parkour_torchrl.terrain import Curriculum


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_initial_levels_are_low_and_columns_even():
    curriculum = Curriculum(10, 5, max_init_level=5)
    rows, cols = curriculum.initial_levels(1000, _gen())
    assert rows.dtype == cols.dtype == torch.long and rows.shape == cols.shape == (1000,)
    assert rows.min() == 0 and rows.max() == 5
    assert torch.bincount(cols).tolist() == [200] * 5
    # clamped to a small grid
    rows, _ = Curriculum(3, 1, max_init_level=5).initial_levels(200, _gen())
    assert rows.max() == 2


def test_promote_demote_stay():
    curriculum = Curriculum(10, 2, promote_distance_ratio=0.8, demote_distance_ratio=0.4, episode_length_s=20.0)
    v = torch.full((4,), 0.5)  # commanded distance 10 m: promote above 8 m, demote below 4 m
    rows = torch.tensor([4, 4, 4, 4])
    new = curriculum.update(rows, torch.tensor([8.5, 7.5, 4.5, 3.5]), v, _gen())
    assert new.tolist() == [5, 4, 4, 3]
    assert curriculum.num_promoted == 1 and curriculum.num_demoted == 1


def test_bottom_is_a_floor_and_top_wraps_to_random_level():
    curriculum = Curriculum(10, 1)
    v = torch.full((500,), 0.8)
    assert curriculum.update(torch.zeros(500, dtype=torch.long), torch.zeros(500), v, _gen()).eq(0).all()
    top = torch.full((500,), 9)
    new = curriculum.update(top, torch.full((500,), 100.0), v, _gen())
    assert new.min() >= 0 and new.max() <= 9
    assert len(new.unique()) == 10  # a uniformly random level, not the top again
    assert curriculum.num_wrapped == 500


def test_update_is_deterministic_from_the_generator():
    curriculum = Curriculum(10, 1)
    args = (torch.full((64,), 9), torch.full((64,), 100.0), torch.full((64,), 0.8))
    assert torch.equal(curriculum.update(*args, _gen(3)), curriculum.update(*args, _gen(3)))


def test_state_dict_round_trip():
    a = Curriculum(10, 4, max_init_level=3)
    a.update(torch.tensor([2, 2]), torch.tensor([100.0, 0.0]), torch.tensor([0.5, 0.5]), _gen())
    b = Curriculum(10, 4)
    b.load_state_dict(a.state_dict())
    assert b.state_dict() == a.state_dict()
    with pytest.raises(ValueError, match="num_rows"):
        Curriculum(5, 4).load_state_dict(a.state_dict())


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"num_rows": 0, "num_cols": 1}, "num_rows"),
        ({"num_rows": 2, "num_cols": 0}, "num_cols"),
        ({"num_rows": 2, "num_cols": 1, "max_init_level": -1}, "max_init_level"),
        ({"num_rows": 2, "num_cols": 1, "demote_distance_ratio": 0.9}, "demote_distance_ratio"),
        ({"num_rows": 2, "num_cols": 1, "episode_length_s": 0.0}, "episode_length_s"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Curriculum(**kwargs)


def test_mismatched_shapes_raise():
    with pytest.raises(ValueError, match="shape"):
        Curriculum(10, 1).update(torch.zeros(3, dtype=torch.long), torch.zeros(2), torch.zeros(3))
