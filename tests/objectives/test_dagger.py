"""DAggerLoss: the student regresses the frozen teacher's deterministic actions and the heading."""

import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl import layout
from parkour_torchrl.modules.student import DEPTH_GRU_STATE_KEY, StudentModel, make_teacher_labeler
from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
from parkour_torchrl.objectives.dagger import DAggerLoss, depth_code_metrics

ENVS, STEPS, HIDDEN = 3, 5, 16


def _segment(envs=ENVS, steps=STEPS, seed=0):
    """A fixed (envs, time) segment as the collector yields it, an episode start inside."""
    torch.manual_seed(seed)
    td = example_teacher_observation(envs * steps).reshape(envs, steps)
    td["heading"] = 0.4 * torch.randn(envs, steps, 2)
    td["depth"] = torch.rand(envs, steps, 1, *layout.DEPTH_PROCESSED_HW) - 0.5
    td["is_init"] = torch.zeros(envs, steps, 1, dtype=torch.bool)
    td["is_init"][1, 2] = True
    td[DEPTH_GRU_STATE_KEY] = 0.1 * torch.randn(envs, steps, 1, HIDDEN)  # the carried state at step 0
    return td


def _models(name="mlp_small"):
    torch.manual_seed(0)
    teacher = TeacherModel(name)
    return teacher, StudentModel.from_teacher(teacher, hidden_size=HIDDEN)


def _total(out, loss):
    return sum(out[k] for k in loss.loss_keys)


def test_keys_are_exposed_and_configurable():
    teacher, student = _models("moe")
    loss = DAggerLoss(student.policy, teacher.policy)
    assert loss.tensor_keys.action == "action" and loss.tensor_keys.yaw_target == "heading"
    assert loss.tensor_keys.teacher_action == "teacher_action" and loss.tensor_keys.yaw == "yaw_estimate"
    assert loss.loss_keys == ["loss_action", "loss_yaw", "loss_moe_aux"]
    assert loss.out_keys == [*loss.loss_keys, "yaw_ok_fraction", "yaw_error_where_used"]
    assert {"depth", "is_init", DEPTH_GRU_STATE_KEY, "scandots", "priv_phys", "heading"} <= set(loss.in_keys)
    out = loss(_segment())
    assert set(out.keys()) == set(loss.out_keys)
    assert 0.0 <= float(out["yaw_ok_fraction"]) <= 1.0
    td = _segment()
    td["heading"][..., 0] = 2.0  # nowhere used
    assert float(loss(td)["yaw_error_where_used"]) == 0.0 and float(loss(td)["yaw_ok_fraction"]) == 0.0

    mlp_teacher, mlp_student = _models("mlp_small")
    mlp_loss = DAggerLoss(mlp_student.policy, mlp_teacher.policy)
    assert mlp_loss.loss_keys == ["loss_action", "loss_yaw"]
    td = _segment()
    default = mlp_loss(td.clone())
    mlp_loss.set_keys(yaw_target="yaw_label")
    td["yaw_label"] = td["heading"].clone()
    assert torch.allclose(mlp_loss(td.clone())["loss_yaw"], default["loss_yaw"])
    td["yaw_label"] = td["heading"] + 1.0
    assert not torch.allclose(mlp_loss(td.clone())["loss_yaw"], default["loss_yaw"])


def test_labels_are_the_teachers_deterministic_actions_and_a_teacherless_loss_reads_them():
    teacher, student = _models("moe")
    loss = DAggerLoss(student.policy, teacher.policy)
    td = _segment()
    out = loss(td)
    teacher.eval()
    with torch.no_grad():
        expected = teacher.policy(td.select(*teacher.policy.in_keys).clone())["loc"]
    assert torch.allclose(td["teacher_action"], expected)  # the mean, no routing noise
    again = DAggerLoss(student.policy)(td)
    assert torch.allclose(again["loss_yaw"], out["loss_yaw"])


def test_gradients_reach_the_depth_encoder_history_encoder_and_actor_not_the_teacher():
    teacher, student = _models("moe")
    loss = DAggerLoss(student.policy, teacher.policy)
    _total(loss(_segment()), loss).backward()
    for name, module in (("depth CNN", student.depth_encoder[0]), ("GRU", student.depth_encoder.gru_module),
                         ("latent/yaw head", student.depth_encoder[2]), ("history encoder", student.history_encoder),
                         ("actor", student.actor)):
        grads = [p.grad for p in module.parameters()]
        assert grads and all(g is not None for g in grads) and any(g.abs().sum() > 0 for g in grads), name
    assert all(p.grad is None for p in teacher.parameters())
    assert all(p.grad is None for p in student.velocity_estimator.parameters())


def test_the_teacher_stays_in_eval_mode():
    teacher, student = _models("moe")
    loss = DAggerLoss(student.policy, teacher.policy).train()
    assert student.policy.training and not teacher.policy.training
    assert not any(m.training for m in teacher.policy.modules())


def test_loss_decreases_on_a_fixed_batch():
    teacher, student = _models("mlp_small")
    loss = DAggerLoss(student.policy, teacher.policy)
    optimizer = torch.optim.Adam(student.trainable_parameters(), lr=1e-3)
    td = _segment()
    first = None
    for _ in range(40):
        out = loss(td.clone())
        total = _total(out, loss)
        first = (out["loss_action"].detach().item(), out["loss_yaw"].detach().item()) if first is None else first
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
    out = loss(td.clone())
    assert float(out["loss_action"].detach()) < 0.5 * first[0] and float(out["loss_yaw"].detach()) < 0.5 * first[1]


def test_a_segment_unrolls_the_gru_from_its_first_stored_state():
    """The stored state at step 0 is read; those stored at later steps are not (the GRU is unrolled from
    step 0, and restarts from zero at an episode start whatever is stored there)."""
    teacher, student = _models("mlp_small")
    loss = DAggerLoss(student.policy, teacher.policy)
    student.eval()
    td = _segment()
    with torch.no_grad():
        a = loss(td.clone())
        later = td.clone()
        later[DEPTH_GRU_STATE_KEY][:, 1:] = 5.0
        b = loss(later)
        first = td.clone()
        first[DEPTH_GRU_STATE_KEY][:, 0] = 5.0
        c = loss(first)
    assert torch.allclose(a["loss_action"], b["loss_action"]) and torch.allclose(a["loss_yaw"], b["loss_yaw"])
    assert not torch.allclose(a["loss_yaw"], c["loss_yaw"])


def test_bad_arguments():
    teacher, student = _models()
    with pytest.raises(ValueError, match="yaw_coeff must be >= 0"):
        DAggerLoss(student.policy, teacher.policy, yaw_coeff=-1.0)
    with pytest.raises(ValueError, match="loss_function"):
        DAggerLoss(student.policy, teacher.policy, loss_function="huber")


def test_eps_labels_read_the_teachers_history_encoder_instead_of_priv_phys():
    teacher, student = _models("mlp_small")
    td = _segment()
    privileged = DAggerLoss(student.policy, make_teacher_labeler(teacher))
    history = DAggerLoss(student.policy, make_teacher_labeler(teacher, physics="history"))
    assert "priv_phys" in privileged.in_keys and "priv_phys" not in history.in_keys
    a, b = td.clone(), td.clone()
    privileged(a)
    history(b)
    with torch.no_grad():
        expected = teacher.policy(td.select(*teacher.policy.in_keys).clone())["loc"]
        x = teacher.policy[2](teacher.policy[0](td.clone()).set(
            "phys_latent", teacher.history_encoder.module(td["actor", "proprio_history"])))["actor_input"]
    assert torch.allclose(a["teacher_action"], expected)
    assert torch.allclose(b["teacher_action"], teacher.actor.module(x))
    with pytest.raises(ValueError, match="physics must be"):
        make_teacher_labeler(teacher, physics="oracle")


def test_aux_coeff_weights_the_students_aux_losses():
    teacher, student = _models("moe")
    teacher.eval(), student.eval()  # no routing noise: the two passes route alike
    td = _segment()
    one = DAggerLoss(student.policy, teacher.policy)(td.clone())["loss_moe_aux"]
    half = DAggerLoss(student.policy, teacher.policy, aux_coeff=0.5)(td.clone())["loss_moe_aux"]
    assert float(one.detach()) > 0
    torch.testing.assert_close(half, 0.5 * one)
    with pytest.raises(TypeError, match="moe_aux_coeff"):  # the former name is gone
        DAggerLoss(student.policy, teacher.policy, moe_aux_coeff=0.5)


def test_depth_code_metrics_tell_a_seeing_cnn_from_a_saturated_one():
    seeing = TensorDict({("next", "depth_code"): torch.rand(4, 6, 32) * 2 - 0.5}, batch_size=[4, 6])
    dead = TensorDict({("next", "depth_code"): torch.full((4, 6, 32), -1.0 + 1e-6)}, batch_size=[4, 6])
    alive, blind = depth_code_metrics(seeing), depth_code_metrics(dead)
    assert alive["depth_code/spread"] == pytest.approx(2 / 12 ** 0.5, abs=0.1) and alive["depth_code/saturated"] == 0.0
    assert blind["depth_code/spread"] == 0.0 and blind["depth_code/saturated"] == 1.0
