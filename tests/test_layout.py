from parkour_torchrl import layout
from parkour_torchrl.robots import go2


def test_actor_input_adds_up_to_591():
    assert sum(w for _, w in layout.ACTOR_INPUT_LAYOUT) == layout.ACTOR_INPUT_DIM == 591


def test_proprio_slices_tile_the_48_vector():
    covered = []
    for name in layout.PROPRIO_KEYS:
        s = layout.proprio_slice(name)
        assert s.stop - s.start == layout.PROPRIO_DIMS[name]
        covered.extend(range(s.start, s.stop))
    assert covered == list(range(48))


def test_joint_order_is_fl_fr_rl_rr():
    assert [n.split("_")[0] for n in go2.JOINT_NAMES[::3]] == ["FL", "FR", "RL", "RR"]
    assert [go2.JOINT_NAMES[i] for i in go2.HIP_JOINT_IDS] == [f"{l}_hip_joint" for l in go2.LEGS]
    assert abs(go2.TOTAL_MASS - 15.2) < 0.05
