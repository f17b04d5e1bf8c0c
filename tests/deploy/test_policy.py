import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl import layout
from parkour_torchrl.deploy.policy import StudentDeployPolicy, TeacherDeployPolicy, TopKExperts, torque_limited_targets
from parkour_torchrl.modules.student import make_teacher_labeler
from parkour_torchrl.modules.teacher import example_teacher_observation
from parkour_torchrl.robots import go2


@pytest.mark.parametrize("batch", [1, 4])
def test_student_deploy_module_gives_the_tensordict_policys_outputs(moe_student, batch):
    policy = StudentDeployPolicy(moe_student)
    proprio, history, depth, _ = policy.example_inputs(batch)
    state = 0.3 * torch.randn(batch, 1, 512)
    td = TensorDict({("actor", "proprio"): proprio, ("actor", "proprio_history"): history, "depth": depth,
                     "depth_gru_state": state, "is_init": torch.zeros(batch, 1, dtype=torch.bool),
                     "heading": torch.zeros(batch, 2)}, [batch])
    with torch.no_grad():
        target, action, yaw, next_state = policy(proprio, history, depth, state)
        td = moe_student.policy(td)
    assert torch.allclose(action, td["action"].clamp(-go2.ACTION_CLIP, go2.ACTION_CLIP), atol=1e-6)
    assert torch.equal(yaw, td["yaw_estimate"])
    assert torch.equal(next_state, td["next", "depth_gru_state"])
    assert torch.allclose(target, torque_limited_targets(td["action"], proprio)[0], atol=1e-6)


def test_teacher_deploy_module_gives_the_teachers_mean_action(moe_teacher):
    policy = TeacherDeployPolicy(moe_teacher)
    td = example_teacher_observation(5)
    with torch.no_grad():
        loc = make_teacher_labeler(moe_teacher)(td.clone())["loc"]
        _, action = policy(td["actor", "proprio"], td["actor", "proprio_history"], td["heading"], td["scandots"],
                           td["priv_phys"], td["priv_robot"])
    assert torch.allclose(action, loc.clamp(-go2.ACTION_CLIP, go2.ACTION_CLIP), atol=1e-6)


def test_targets_keep_the_pd_torque_within_the_limits_and_pass_unsaturated_ones():
    torch.manual_seed(0)
    proprio = torch.randn(64, layout.PROPRIO_DIM)
    action = 6 * torch.randn(64, go2.NUM_JOINTS)
    target, clipped = torque_limited_targets(action, proprio)
    q = torch.tensor(go2.DEFAULT_JOINT_POS_VEC) + proprio[:, layout.proprio_slice("joint_pos")] / layout.PROPRIO_SCALES["joint_pos"]
    qdot = proprio[:, layout.proprio_slice("joint_vel")] / layout.PROPRIO_SCALES["joint_vel"]
    torque = go2.KP * (target - q) - go2.KD * qdot
    limit = torch.tensor(go2.TORQUE_LIMIT_VEC)
    assert bool((torque.abs() <= limit + 1e-4).all())
    assert bool((clipped.abs() <= go2.ACTION_CLIP).all())
    unclipped = torch.tensor(go2.DEFAULT_JOINT_POS_VEC) + go2.ACTION_SCALE * clipped
    free_torque = go2.KP * (unclipped - q) - go2.KD * qdot
    within = free_torque.abs() < limit
    assert within.any() and (~within).any()
    assert torch.allclose(target[within], unclipped[within])  # an unsaturated target is the env's own
    # a saturated one gives the torque the env's actuators clip to
    assert torch.allclose(torque[~within], free_torque.clamp(-limit, limit)[~within], atol=1e-4)


def test_top_k_experts_computes_only_the_selected_experts(moe_teacher):
    moe = moe_teacher.actor.net.moe
    x = torch.randn(6, moe.in_features)
    with torch.no_grad():
        expected = moe(x)[0]
        _, chosen, _, _ = moe.route(x)
        unused = sorted(set(range(moe.num_experts)) - set(chosen.unique().tolist()))
        assert unused, "the test needs an expert that no row selects"
        saved = moe.weight.data.clone()
        try:
            moe.weight.data[unused] = float("nan")  # a dense evaluation would turn every output NaN
            actual = TopKExperts(moe)(x)
        finally:
            moe.weight.data.copy_(saved)
    assert torch.allclose(actual, expected, atol=1e-5)
