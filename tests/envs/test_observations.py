import math

import torch

from parkour_torchrl import layout
from parkour_torchrl.envs import observations as O
from parkour_torchrl.robots import go2


def test_proprio_components_have_layout_widths_scales_and_concat_order(make_state):
    n = 3
    q = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64).repeat(n, 1) + 0.1
    qd = torch.full((n, 12), 2.0, dtype=torch.float64)
    tilt = torch.tensor([[math.cos(0.15), math.sin(0.15), 0.0, 0.0]] * n, dtype=torch.float64)  # roll 0.3
    state = make_state(n, quat=tilt, ang_vel=torch.tensor([[1.0, 2.0, 3.0]] * n, dtype=torch.float64),
                       joint_pos=q, joint_vel=qd)
    contact = torch.tensor([[True, False, True, False]] * n)
    comps = O.proprio_components(state, torch.full((n,), 0.6, dtype=torch.float64),
                                 torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64),
                                 torch.full((n, 12), -1.0), contact)
    assert list(comps) == list(layout.PROPRIO_KEYS)
    torch.testing.assert_close(comps["ang_vel"][0], torch.tensor([0.25, 0.5, 0.75], dtype=torch.float64))
    torch.testing.assert_close(comps["rotation"][0], torch.tensor([0.3, 0.0], dtype=torch.float64))
    torch.testing.assert_close(comps["command"][0], torch.tensor([0.0, 0.0, 0.6], dtype=torch.float64))
    torch.testing.assert_close(comps["joint_pos"], torch.full((n, 12), 0.1, dtype=torch.float64))
    torch.testing.assert_close(comps["joint_vel"], torch.full((n, 12), 0.1, dtype=torch.float64))
    assert comps["foot_contact"][0].tolist() == [0.5, -0.5, 0.5, -0.5]
    flat = O.concat_proprio(comps)
    assert flat.shape == (n, layout.PROPRIO_DIM)
    torch.testing.assert_close(flat[:, layout.proprio_slice("last_action")], torch.full((n, 12), -1.0, dtype=torch.float64))


def test_foot_contact_is_filtered_with_previous_step():
    force = torch.zeros(1, 4, 3)
    force[0, 0, 2] = 2.5
    raw, filt = O.foot_contact(force, torch.tensor([[False, False, True, False]]))
    assert raw.tolist() == [[True, False, False, False]]
    assert filt.tolist() == [[True, False, True, False]]


def test_heading_points_at_goals_relative_to_yaw():
    base = torch.tensor([[0.0, 0.0, 0.3]], dtype=torch.float64)
    target, nxt = O.goal_yaws(base, torch.tensor([[1.0, 1.0, 0.0]], dtype=torch.float64),
                              torch.tensor([[-1.0, 0.0, 0.0]], dtype=torch.float64))
    h = O.heading(torch.tensor([0.5], dtype=torch.float64), target, nxt)
    torch.testing.assert_close(h[0], torch.tensor([math.pi / 4 - 0.5, math.pi - 0.5], dtype=torch.float64))


def test_scandots_rotate_with_yaw_and_clip():
    offsets = O.scandot_offsets()
    assert offsets.shape == (layout.SCANDOTS_DIM, 2)
    step_ahead = lambda xy: torch.where(xy[..., 0] > 0.5, 0.2, 0.0).to(xy.dtype)  # a 0.2 m step at x > 0.5
    base = torch.tensor([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 3.0]], dtype=torch.float64)
    yaw = torch.tensor([0.0, math.pi, 0.0], dtype=torch.float64)
    scan = O.scandots(base, yaw, offsets, step_ahead)
    ahead = offsets[:, 0] > 0.5
    torch.testing.assert_close(scan[0, ahead], torch.zeros(int(ahead.sum()), dtype=torch.float64))
    torch.testing.assert_close(scan[0, ~ahead], torch.full((int((~ahead).sum()),), 0.2, dtype=torch.float64))
    # facing backwards the step is behind: every forward point reads flat ground.
    assert (scan[1, ahead] == 0.2).all()
    assert (scan[2] == 1.0).all()  # clipped


def test_priv_vectors_follow_layout(make_state):
    n = 2
    state = make_state(n, yaw=torch.full((n,), math.pi / 2), lin_vel_world=torch.tensor([[0.0, 1.0, 0.0]] * n, dtype=torch.float64))
    pr = O.priv_robot(state)
    assert pr.shape == (n, layout.PRIV_ROBOT_DIM)
    torch.testing.assert_close(pr[0, :3], torch.tensor([2.0, 0.0, 0.0], dtype=torch.float64), atol=1e-6, rtol=0)
    assert (pr[:, 3:] == 0).all()
    phys = O.priv_phys(torch.ones(n, 3), torch.full((n,), 2.0), torch.full((n,), 0.7), torch.full((n, 12), 1.1),
                       torch.full((n, 12), 0.9))
    assert phys.shape == (n, layout.PRIV_PHYS_DIM)
    assert phys[0, 3].item() == 2.0 and abs(phys[0, 4].item() - 0.7) < 1e-6
    assert torch.allclose(phys[0, 5:17], torch.tensor(1.1)) and torch.allclose(phys[0, 17:], torch.tensor(0.9))
