"""MoEPPOLoss: a ClipPPOLoss for any MoE policy (issue 26, item 2)."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules import SparseMoE, SparseMoEModule
from parkour_torchrl.objectives import MoEPPOLoss, TeacherPPOLoss


def _actor(seed=0):
    torch.manual_seed(seed)
    layers = []
    for prefix, (i, o) in (("moe1", (6, 8)), ("moe2", (8, 4))):
        moe = SparseMoE(i, o, num_experts=4, top_k=2)
        with torch.no_grad():  # non-zero gates, so that the noise changes the routing
            moe.w_gate.normal_()
            moe.w_noise.normal_()
        layers.append(SparseMoEModule(moe, in_keys=["obs" if prefix == "moe1" else "h"],
                                      out_keys=["h" if prefix == "moe1" else "param"], prefix=prefix))
    layers.append(TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]))
    return ProbabilisticActor(TensorDictSequential(*layers), in_keys=["loc", "scale"],
                              distribution_class=TanhNormal, return_log_prob=True)


def _batch(actor, n=256):
    with torch.no_grad():
        data = actor(TensorDict(obs=torch.randn(n, 6), batch_size=[n]))
    data["advantage"], data["value_target"] = torch.randn(n, 1), torch.randn(n, 1)
    return data


def _critic():
    return ValueOperator(torch.nn.Linear(6, 1), in_keys=["obs"])


def test_plain_clip_ppo_loss_redraws_the_noise_and_drops_the_aux_losses():
    actor = _actor()
    out = ClipPPOLoss(actor, _critic())(_batch(actor))
    assert float(out["clip_fraction"]) > 0  # the motivation: clipped before any update
    assert not any(k.endswith("_aux") for k in out.keys())


def test_moe_ppo_loss_starts_at_ratio_one_and_adds_each_layer_aux_loss():
    actor = _actor()
    loss = MoEPPOLoss(actor, _critic())
    data = _batch(actor)
    out = loss(data)
    assert float(out["clip_fraction"]) == 0.0
    torch.testing.assert_close(out["mean_ratio"], torch.tensor(1.0))
    torch.testing.assert_close(out["max_ratio"], torch.tensor(1.0))
    torch.testing.assert_close(out["loss_moe1_aux"], data["moe1", "aux_loss"].mean())
    torch.testing.assert_close(out["loss_moe2_aux"], data["moe2", "aux_loss"].mean())
    assert {"loss_moe1_aux", "loss_moe2_aux"} <= set(loss.out_keys)
    assert ("moe1", "noise") in loss.in_keys and ("moe2", "noise") in loss.in_keys
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    for layer in (actor.module[0].module[0], actor.module[0].module[1]):
        assert layer.moe.w_gate.grad.abs().sum() > 0
    assert not actor.module[0].module[0].replay_noise  # the flag is back off after the loss


def test_summed_aux_losses_and_no_replay():
    actor = _actor()
    data = _batch(actor)
    out = MoEPPOLoss(actor, _critic(), aux_losses="sum")(data)
    torch.testing.assert_close(out["loss_aux"], data["moe1", "aux_loss"].mean() + data["moe2", "aux_loss"].mean())
    assert "loss_moe1_aux" not in out.keys()
    drawn = MoEPPOLoss(actor, _critic(), replay_noise=False)(data)
    assert float(drawn["clip_fraction"]) > 0
    with pytest.raises(ConfigError, match="aux_losses must be one of"):
        MoEPPOLoss(actor, _critic(), aux_losses="mean")


def test_the_teacher_loss_is_a_moe_ppo_loss():
    assert issubclass(TeacherPPOLoss, MoEPPOLoss)
