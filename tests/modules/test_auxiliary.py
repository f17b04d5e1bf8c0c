"""The aux-loss interface: what an actor declares, what the wrapper of a network writes, and the errors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules import (
    MOE_AUX_LOSS_KEY,
    MOE_NOISE_KEY,
    NetworkActor,
    TeacherModel,
    aux_loss_keys,
    make_actor,
    replay_keys,
    replay_recorded_noise,
)


class _Penalised(nn.Module):
    aux_loss_names = ("a", "b")

    def __init__(self, returns: int = 3, shape=()):
        super().__init__()
        self.linear = nn.Linear(591, 12)
        self.returns, self.shape = returns, shape

    def forward(self, x):
        loc = self.linear(x)
        losses = [loc.square().mean().reshape(self.shape), 2 * loc.abs().mean().reshape(self.shape)]
        return (loc, *losses)[: self.returns]


def _td(n=4):
    return TensorDict({"actor_input": torch.randn(n, 591)}, [n])


def test_the_moe_declares_its_loss_and_noise_and_the_mlp_nothing():
    assert aux_loss_keys(make_actor("moe")) == {"moe_aux": MOE_AUX_LOSS_KEY}
    assert replay_keys(make_actor("moe")) == [MOE_NOISE_KEY]
    assert aux_loss_keys(make_actor("mlp_small")) == {} and replay_keys(make_actor("mlp_small")) == []


def test_a_network_actor_writes_each_declared_loss_broadcast_with_its_gradient():
    net = _Penalised()
    actor = NetworkActor(net)
    assert actor.aux_loss_keys == {"a": ("aux_loss", "a"), "b": ("aux_loss", "b")}
    td = actor(_td())
    loc = net.linear(td["actor_input"])
    torch.testing.assert_close(td["aux_loss", "a"], loc.square().mean().expand(4))
    td["aux_loss", "b"].mean().backward()
    assert float(net.linear.weight.grad.abs().sum()) > 0


@pytest.mark.parametrize("net, match", [
    (_Penalised(returns=2), r"must return \(loc, a, b\); got tuple of length 2"),
    (_Penalised(shape=(1, 1)), None),  # one element: accepted as a scalar
    (_Penalised(shape=(1,)), None),
])
def test_a_network_must_return_what_it_declares(net, match):
    if match is None:
        assert NetworkActor(net)(_td())["aux_loss", "a"].shape == (4,)
    else:
        with pytest.raises(ValueError, match=match):
            NetworkActor(net)(_td())


def test_bad_declarations_and_modules_are_refused():
    bad = nn.Linear(591, 12)
    bad.aux_loss_names = "a"
    with pytest.raises(ConfigError, match="sequence of names"):
        NetworkActor(bad)
    twice = nn.Linear(591, 12)
    twice.aux_loss_names = ("a", "a")
    with pytest.raises(ConfigError, match="repeats"):
        NetworkActor(twice)
    with pytest.raises(ConfigError, match="pass its network"):
        TeacherModel(TensorDictModule(nn.Linear(591, 12), in_keys=["actor_input"], out_keys=["loc"]))
    first, second = NetworkActor(_Penalised()), NetworkActor(_Penalised())
    second.aux_loss_keys = {"a": ("other", "a")}
    with pytest.raises(ConfigError, match="'a' is declared for two entries"):
        aux_loss_keys(nn.ModuleList([first, second]))


def test_teacher_model_arguments_for_zoo_and_networks():
    with pytest.raises(ConfigError, match="apply to zoo names only"):
        TeacherModel(nn.Linear(591, 12), top_k=2)
    with pytest.raises(ConfigError, match="named by itself"):
        TeacherModel("moe", name="mine")
    with pytest.raises(ConfigError, match="do not pass actor="):
        TeacherModel.from_config(TeacherModel("mlp_small").config, actor=nn.Linear(591, 12))
    assert TeacherModel(nn.Linear(591, 12)).name == "Linear"


def test_replay_recorded_noise_replays_the_moe_and_leaves_an_mlp_alone():
    moe, mlp = make_actor("moe"), make_actor("mlp_small")
    collected = moe(_td())
    with replay_recorded_noise(nn.ModuleList([moe, mlp])):
        assert moe.replay_noise
        assert torch.equal(moe(collected.exclude("loc").clone())["loc"], collected["loc"])
    assert not moe.replay_noise
    with replay_recorded_noise(mlp):  # nothing to replay: a no-op, not an error
        pass


def test_an_aux_loss_may_not_take_the_name_of_a_losss_own_term():
    from parkour_torchrl.modules import StudentModel
    from parkour_torchrl.objectives import DAggerLoss, TeacherPPOLoss

    net = nn.Linear(591, 12)
    net.aux_loss_names = ("critic",)
    model = TeacherModel(net)
    with pytest.raises(ConfigError, match=r"\['critic'\] would overwrite"):
        TeacherPPOLoss(model.policy, model.critic)
    net = nn.Linear(591, 12)
    net.aux_loss_names = ("yaw",)
    teacher = TeacherModel(net)
    with pytest.raises(ConfigError, match=r"\['yaw'\] would overwrite"):
        DAggerLoss(StudentModel.from_teacher(teacher, hidden_size=8).policy, teacher.policy)
