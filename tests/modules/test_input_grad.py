import copy

import pytest
import torch
from torch import nn

from parkour_torchrl.modules.input_grad import InputColumnsGradLinear
from parkour_torchrl.modules.teacher import TRAINED_INPUT_COLUMNS, TeacherModel, example_teacher_observation


def _plain_first_layer(model: nn.Module) -> nn.Module:
    """The same model with its InputColumnsGradLinear put back to an nn.Linear of the same parameters."""
    plain = copy.deepcopy(model)
    for parent in plain.modules():
        for name, child in parent.named_children():
            if isinstance(child, InputColumnsGradLinear):
                layer = nn.Linear(child.in_features, child.out_features)
                layer.weight, layer.bias = child.weight, child.bias
                setattr(parent, name, layer)
                return plain
    raise AssertionError("the teacher's actor has no InputColumnsGradLinear")


@pytest.mark.parametrize("name", ["moe", "mlp_small"])
def test_teacher_gradients_equal_those_of_a_plain_first_layer(name):
    torch.manual_seed(0)
    model = TeacherModel(name)
    plain = _plain_first_layer(model)
    obs = example_teacher_observation(batch_size=64)
    grads = []
    for m in (model, plain):
        m.zero_grad()
        torch.manual_seed(1)  # the MoE's routing noise
        td = m.policy(obs.clone())
        (td["loc"].square().sum() + td["action_log_prob"].sum()).backward()
        grads.append({k: p.grad.clone() for k, p in m.named_parameters() if p.grad is not None})
        encoders = list(m.policy.module[0].parameters()) + list(m.policy.module[1].parameters())
        # the scandots and physics encoders get their gradient through the limited first layer
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoders)
    assert grads[0].keys() == grads[1].keys()
    for key in grads[0]:
        torch.testing.assert_close(grads[0][key], grads[1][key], rtol=1e-5, atol=1e-6, msg=key)
    assert model.state_dict().keys() == plain.state_dict().keys()


def test_the_columns_are_the_encoders_latents():
    from parkour_torchrl import layout

    assert TRAINED_INPUT_COLUMNS == slice(layout.actor_input_slice("perception_latent").start,
                                          layout.actor_input_slice("phys_latent").stop)
    with pytest.raises(ValueError, match="contiguous slice"):
        InputColumnsGradLinear(4, 2, grad_columns=[0, 1])
