"""examples/custom_actor.py: an actor defined outside the package trains in the teacher, its aux loss included."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from parkour_torchrl.errors import CheckpointError, ConfigError
from parkour_torchrl.modules import StudentModel, TeacherModel
from parkour_torchrl.modules.teacher import ACTOR_INPUT_KEY, example_teacher_observation
from parkour_torchrl.objectives import DAggerLoss, TeacherPPOLoss
from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "custom_actor.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("custom_actor_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def trained(example):
    """A teacher on the example's aux-loss network, one collected batch, and one PPO step on it."""
    torch.manual_seed(0)
    net = example.ResidualMLPWithActionPenalty()
    model = TeacherModel(net)
    batch = example.collect_batch(model, num_envs=4, steps=8)
    net_before = {k: v.clone() for k, v in net.state_dict().items()}
    figures = example.ppo_step(model, batch)
    return model, net, batch, net_before, figures


def test_the_teacher_acts_with_the_custom_network(example):
    torch.manual_seed(0)
    net = example.ResidualMLP()
    model = TeacherModel(net)
    assert model.name == "ResidualMLP" and model.config["actor_module"] == "ResidualMLP"
    td = model.policy(example_teacher_observation(5))
    torch.testing.assert_close(td["loc"], net(td[ACTOR_INPUT_KEY]))
    assert {id(p) for p in net.parameters()} <= {id(p) for p in model.actor_critic_parameters()}


def test_one_ppo_step_trains_the_network_and_its_aux_loss_is_in_the_total(trained):
    model, net, batch, net_before, figures = trained
    assert "loss_action_l2" in figures and figures["loss_action_l2"] > 0
    parts = sum(v for k, v in figures.items() if k.startswith("loss_"))
    assert figures["total"] == pytest.approx(parts, rel=1e-6)
    changed = [k for k, v in net.state_dict().items() if not torch.equal(v, net_before[k])]
    assert changed == list(net_before)  # every weight of the network took the step


def test_the_aux_loss_reaches_the_network_through_the_ppo_loss(example, trained):
    model, net, batch, _, _ = trained
    loss = TeacherPPOLoss(model.policy, model.critic)
    assert "loss_action_l2" in loss.out_keys
    model.zero_grad()
    loss(batch.reshape(-1))["loss_action_l2"].backward()
    assert float(net.head[1].weight.grad.abs().sum()) > 0
    # with the weight at zero the term is zero: it is the network's own loss, nothing the loss invents
    net.weight = 0.0
    try:
        assert float(loss(batch.reshape(-1))["loss_action_l2"].detach()) == 0.0
    finally:
        net.weight = 1e-2


def test_the_model_reloads_with_the_network_supplied_again(example, trained, tmp_path):
    model, _, batch, _, _ = trained
    path = save_checkpoint(make_training_checkpoint(iteration=0, model=model, optimizers={}), tmp_path / "last.pt")
    probe = batch[:, 0].select(ACTOR_INPUT_KEY)
    reloaded = TeacherModel.from_checkpoint(path, actor=example.ResidualMLPWithActionPenalty())
    assert torch.equal(reloaded.actor(probe.clone())["loc"], model.actor(probe.clone())["loc"])
    with pytest.raises(ConfigError, match=r"ResidualMLPWithActionPenalty network .* pass a fresh one"):
        TeacherModel.from_checkpoint(path)
    with pytest.raises(ConfigError, match="got actor=ResidualMLP$"):
        TeacherModel.from_checkpoint(path, actor=example.ResidualMLP())
    with pytest.raises(CheckpointError, match="does not fit"):
        TeacherModel.from_checkpoint(path, actor=example.ResidualMLPWithActionPenalty(width=64))


def test_the_student_copies_the_network_and_distils_its_aux_loss(example, trained, tmp_path):
    model = trained[0]
    student = StudentModel.from_teacher(model, hidden_size=16)
    assert student.name == "ResidualMLPWithActionPenalty"
    td = example_teacher_observation(2 * 3).reshape(2, 3)
    td["depth"] = torch.zeros(2, 3, 1, 58, 87)
    td["is_init"] = torch.zeros(2, 3, 1, dtype=torch.bool)
    loss = DAggerLoss(student.policy, model.policy)
    assert loss.loss_keys == ["loss_action", "loss_yaw", "loss_action_l2"]
    out = loss(td)
    assert float(out["loss_action_l2"].detach()) > 0
    path = save_checkpoint(make_training_checkpoint(iteration=0, model=student, optimizers={}), tmp_path / "s.pt")
    again = StudentModel.from_checkpoint(path, actor=example.ResidualMLPWithActionPenalty())
    assert again.load_state_dict(student.state_dict()) is not None
    with pytest.raises(ConfigError, match="pass a fresh one"):
        StudentModel.from_checkpoint(path)


def test_the_example_runs(example, capsys):
    example.main()
    printed = capsys.readouterr().out
    assert "ResidualMLP:" in printed and "loss_action_l2" in printed
    assert printed.count("same actions True") == 2
