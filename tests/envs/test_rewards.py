import math

import pytest
import torch

from parkour_torchrl.errors import ConfigError

from parkour_torchrl.envs import rewards as R
from parkour_torchrl.robots import go2

DT = go2.POLICY_DT
N = 4


def _ctx(state, **kw):
    base = dict(
        state=state, action=torch.zeros(N, 12), last_action=torch.zeros(N, 12),
        last_joint_vel=torch.zeros(N, 12, dtype=torch.float64), last_joint_torque=torch.zeros(N, 12, dtype=torch.float64),
        dt=DT, default_joint_pos=torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64),
        is_flat=torch.ones(N, dtype=torch.bool), command_vel=torch.full((N,), 0.5, dtype=torch.float64),
        goal_pos=torch.tensor([[3.0, 0.0, 0.0]] * N, dtype=torch.float64), target_yaw=torch.zeros(N, dtype=torch.float64),
        contact_filtered=torch.zeros(N, 4, dtype=torch.bool), feet_on_edge=torch.zeros(N, 4, dtype=torch.bool),
        terrain_level=torch.zeros(N, dtype=torch.long),
    )
    base.update(kw)
    return R.RewardContext(**base)


def _default_pose(n=N):
    return torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64).repeat(n, 1)


def test_paper_scales_cover_every_term_with_table_iii_signs():
    assert set(R.PAPER_REWARD_SCALES) == set(R.REWARD_TERMS) - set(R.OPTIONAL_REWARD_TERMS)
    positive = {k for k, v in R.PAPER_REWARD_SCALES.items() if v > 0}
    assert positive == {"tracking_goal_vel", "tracking_yaw"}


def test_tracking_goal_vel_saturates_at_command_and_penalises_going_backwards(make_state):
    v = torch.tensor([[0.25, 0, 0], [1.0, 0, 0], [-0.5, 0, 0], [0, 0.5, 0]], dtype=torch.float64)
    ctx = _ctx(make_state(lin_vel_world=v, joint_pos=_default_pose()))
    value = R.tracking_goal_vel(ctx)
    torch.testing.assert_close(value, torch.tensor([0.5, 1.0, -1.0, 0.0], dtype=torch.float64), atol=1e-4, rtol=0)


def test_tracking_yaw_is_one_when_facing_goal_and_wraps(make_state):
    ctx = _ctx(make_state(yaw=torch.tensor([0.0, 1.0, math.pi - 0.1, -math.pi + 0.1])),
               target_yaw=torch.tensor([0.0, 0.0, -math.pi + 0.1, math.pi - 0.1], dtype=torch.float64))
    value = R.tracking_yaw(ctx)
    torch.testing.assert_close(value, torch.tensor([1.0, math.exp(-1.0), math.exp(-0.2), math.exp(-0.2)],
                                                   dtype=torch.float64))


def test_lin_vel_z_is_halved_off_flat_tiles_and_orientation_only_on_flat(make_state):
    tilt = torch.tensor([[math.cos(0.2), math.sin(0.2), 0.0, 0.0]] * N, dtype=torch.float64)  # roll 0.4
    state = make_state(quat=tilt, lin_vel_world=torch.tensor([[0.0, 0.0, 1.0]] * N, dtype=torch.float64))
    flat = torch.tensor([True, False, True, False])
    ctx = _ctx(state, is_flat=flat)
    vz2 = state.base_lin_vel[:, 2].square()
    torch.testing.assert_close(R.lin_vel_z(ctx), torch.where(flat, vz2, 0.5 * vz2))
    orient = R.orientation(ctx)
    assert (orient[~flat] == 0).all()
    torch.testing.assert_close(orient[flat], torch.full((2,), math.sin(0.4) ** 2, dtype=torch.float64))


def test_joint_terms_on_hand_built_errors(make_state):
    q = _default_pose()
    q[:, 0] += 0.2  # FL hip
    q[:, 1] += 0.1  # FL thigh (not a hip)
    qd = torch.zeros(N, 12, dtype=torch.float64)
    qd[:, 2] = 0.4
    tau = torch.full((N, 12), 2.0, dtype=torch.float64)
    ctx = _ctx(make_state(joint_pos=q, joint_vel=qd, joint_torque=tau),
               action=torch.ones(N, 12), last_action=torch.zeros(N, 12))
    torch.testing.assert_close(R.hip_pos(ctx), torch.full((N,), 0.04, dtype=torch.float64))
    torch.testing.assert_close(R.dof_error(ctx), torch.full((N,), 0.05, dtype=torch.float64))
    torch.testing.assert_close(R.dof_acc(ctx), torch.full((N,), (0.4 / DT) ** 2, dtype=torch.float64))
    torch.testing.assert_close(R.torques(ctx), torch.full((N,), 48.0, dtype=torch.float64))
    torch.testing.assert_close(R.delta_torques(ctx), torch.full((N,), 48.0, dtype=torch.float64))
    torch.testing.assert_close(R.action_rate(ctx), torch.full((N,), math.sqrt(12.0), dtype=torch.float64))


def test_contact_terms_count_bodies_and_feet(make_state):
    body_force = torch.zeros(N, 9, 3, dtype=torch.float64)
    body_force[1, 0, 2] = 5.0  # base
    body_force[1, 3, 0] = 0.2  # a thigh, just over 0.1 N
    body_force[2, 5, 1] = 0.05  # below threshold
    foot_force = torch.zeros(N, 4, 3, dtype=torch.float64)
    foot_force[:, :, 2] = 20.0
    foot_force[3, 1, 0] = 100.0  # stumbling on a wall
    on_edge = torch.zeros(N, 4, dtype=torch.bool)
    on_edge[:, :2] = True
    ctx = _ctx(make_state(collision_force=body_force, foot_force=foot_force),
               contact_filtered=torch.tensor([[True, False, True, True]] * N), feet_on_edge=on_edge,
               terrain_level=torch.tensor([0, 4, 9, 3]))
    assert R.collision(ctx).tolist() == [0.0, 2.0, 0.0, 0.0]
    assert R.feet_stumble(ctx).tolist() == [0.0, 0.0, 0.0, 1.0]
    # one foot in contact on an edge; only above level 3
    assert R.feet_edge(ctx).tolist() == [0.0, 1.0, 1.0, 0.0]


def test_feet_edge_is_gated_by_difficulty_so_small_grids_can_have_it():
    # EP's terrain_levels > 3 on 10 rows is difficulty >= 4/9; a row index never fired on 4 rows
    fired = lambda difficulty, rows: [r for r in range(rows) if r > R.feet_edge_min_level(difficulty, rows)]
    assert fired(4 / 9, 10) == [4, 5, 6, 7, 8, 9]
    assert fired(4 / 9, 4) == [2, 3]
    assert fired(0.0, 4) == [0, 1, 2, 3] and fired(1.0, 4) == [3] and fired(0.0, 1) == [0] and fired(0.5, 1) == []


def _rewards(ctx, terms, clip_at_zero=True):
    total, scaled = R.reward_matrix(ctx, tuple(terms.values()), R.reward_coefficients(tuple(terms.values()), DT),
                                    clip_at_zero)
    return total, {name: scaled[:, k] for k, name in enumerate(terms)}


def test_reward_matrix_scales_by_weight_and_dt_and_clips_total_at_zero(make_state):
    state = make_state(lin_vel_world=torch.tensor([[0.5, 0, 0]] * N, dtype=torch.float64), joint_pos=_default_pose())
    body_force = torch.zeros(N, 9, 3, dtype=torch.float64)
    body_force[0, 0, 2] = 10.0
    state.collision_force = body_force
    terms = {name: R.PAPER_REWARD_TERMS[name] for name in ("tracking_goal_vel", "collision")}
    total, scaled = _rewards(_ctx(state), terms)
    assert scaled["tracking_goal_vel"][1].item() == pytest.approx(1.5 * DT, rel=1e-4)
    assert scaled["collision"][0].item() == pytest.approx(-10.0 * DT)
    assert total[0].item() == 0.0  # 0.03 - 0.2 < 0, clipped
    assert total[1].item() == pytest.approx(1.5 * DT, rel=1e-4)
    unclipped, _ = _rewards(_ctx(state), terms, clip_at_zero=False)
    assert unclipped[0].item() == pytest.approx((1.5 - 10.0) * DT, rel=1e-3)


def test_the_weights_only_reward_path_is_gone():
    # one way in: RewardTerm (a config's bare weight is resolved by resolve_reward_terms)
    for name in ("compute_rewards", "compute_reward_matrix", "validate_reward_scales", "_as_terms"):
        assert not hasattr(R, name), name
    from parkour_torchrl.envs.step_math import StepMath

    with pytest.raises(ConfigError, match=r"^reward_terms\['torques'\] must be a RewardTerm, got -1e-05$"):
        StepMath({"torques": -1e-5}, True, DT)


def test_paper_reward_terms_are_the_table_iii_functions_and_weights():
    assert list(R.PAPER_REWARD_TERMS) == list(R.PAPER_REWARD_SCALES)
    for name, term in R.PAPER_REWARD_TERMS.items():
        assert term.func is R.REWARD_TERMS[name] and term.weight == R.PAPER_REWARD_SCALES[name] and term.params == {}


def test_a_term_of_your_own_with_params_sums_with_the_built_in_ones(make_state):
    state = make_state(lin_vel_world=torch.tensor([[0.5, 0, 0]] * N, dtype=torch.float64), joint_pos=_default_pose())
    height = R.RewardTerm(lambda ctx, target: (ctx.state.base_pos[:, 2] - target).square(), -2.0, params={"target": 0.3})
    total, terms = _rewards(_ctx(state), {"tracking_goal_vel": R.PAPER_REWARD_TERMS["tracking_goal_vel"],
                                          "height": height}, clip_at_zero=False)
    torch.testing.assert_close(terms["height"], torch.full((N,), -2.0 * DT * 0.09, dtype=torch.float64))
    torch.testing.assert_close(total, terms["tracking_goal_vel"] + terms["height"])
    with pytest.raises(ValueError, match="RewardTerm.weight must be a finite number"):
        R.RewardTerm(R.torques, float("inf"))


def test_an_optional_term_is_off_by_default_and_on_by_its_weight_alone():
    assert "alive" not in R.resolve_reward_terms()
    terms = R.resolve_reward_terms({"alive": 0.5})
    assert terms["alive"].weight == 0.5 and list(terms)[-1] == "alive"
    with pytest.raises(ConfigError, match="'alivee'.*alive"):
        R.resolve_reward_terms({"alivee": 0.5})
