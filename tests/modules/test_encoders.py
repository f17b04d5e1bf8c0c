import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from parkour_torchrl.layout import PRIV_PHYS_DIM, PROPRIO_DIM, SCANDOTS_DIM
from parkour_torchrl.modules import (
    DepthEncoder,
    HistoryEncoder,
    PhysicsEncoder,
    ScandotsEncoder,
    VelocityEstimator,
    make_critic_net,
)
from parkour_torchrl.modules.encoders import DepthBackbone


def _linear_widths(module):
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, torch.nn.Linear)]


def test_scandots_encoder_layout_and_tanh_range():
    enc = ScandotsEncoder()
    assert _linear_widths(enc) == [(SCANDOTS_DIM, 128), (128, 64), (64, 32)]
    out = enc(100 * torch.randn(6, SCANDOTS_DIM))
    assert out.shape == (6, 32) and out.abs().max() <= 1.0


def test_physics_encoder_layout():
    enc = PhysicsEncoder()
    assert _linear_widths(enc) == [(PRIV_PHYS_DIM, 64), (64, 20)]
    assert enc(torch.randn(2, 5, PRIV_PHYS_DIM)).shape == (2, 5, 20)


def test_history_encoder_flat_and_stacked_inputs_agree():
    enc = HistoryEncoder()
    history = torch.randn(3, 10, PROPRIO_DIM)
    torch.testing.assert_close(enc(history), enc(history.reshape(3, 480)))
    assert enc(history).shape == (3, 20)
    # Time order matters: the convolution is not permutation invariant.
    assert not torch.allclose(enc(history), enc(history.flip(1)))
    with pytest.raises(ValueError, match="480"):
        enc(torch.randn(3, 479))


def test_velocity_estimator_padding():
    est = VelocityEstimator(pad_to_robot_latent=True)
    out = est(torch.randn(4, PROPRIO_DIM))
    assert out.shape == (4, 9) and torch.count_nonzero(out[:, 3:]) == 0
    assert _linear_widths(est) == [(48, 128), (128, 64), (64, 3)]


def test_critic_net_layout():
    critic = make_critic_net(100)
    assert _linear_widths(critic) == [(100, 512), (512, 256), (256, 128), (128, 1)]
    assert critic(torch.randn(7, 100)).shape == (7, 1)


def test_bad_widths_raise():
    with pytest.raises(ValueError, match="132"):
        ScandotsEncoder()(torch.randn(2, 131))
    with pytest.raises(ValueError, match="58, 87"):
        DepthBackbone()(torch.randn(2, 1, 60, 87), torch.randn(2, 48))


def _depth_td(batch_shape):
    return TensorDict(
        {
            "depth": torch.rand(*batch_shape, 1, 58, 87) - 0.5,
            ("actor", "proprio"): torch.randn(*batch_shape, PROPRIO_DIM),
            "is_init": torch.zeros(*batch_shape, 1, dtype=torch.bool),
        },
        batch_size=batch_shape,
    )


def test_depth_encoder_step_outputs_and_primer():
    torch.manual_seed(0)
    enc = DepthEncoder(hidden_size=16)
    primer = enc.make_tensordict_primer()
    assert "depth_gru_state" in primer.primers.keys()
    td = _depth_td([3])
    td["depth_gru_state"] = torch.zeros(3, 1, 16)
    out = enc(td)
    assert out["depth_latent"].shape == (3, 32) and out["depth_latent"].abs().max() <= 1
    assert out["yaw_estimate"].shape == (3, 2) and out["yaw_estimate"].abs().max() <= 1.5
    assert out["next", "depth_gru_state"].shape == (3, 1, 16)
    # The state carries memory: the same frame with another state gives another latent.
    td2 = _depth_td([3])
    td2.update(td.select("depth", ("actor", "proprio")))
    td2["depth_gru_state"] = out["next", "depth_gru_state"]
    assert not torch.allclose(enc(td2)["depth_latent"], out["depth_latent"])


def test_depth_encoder_recurrent_mode_equals_step_by_step_with_resets():
    torch.manual_seed(0)
    enc = DepthEncoder(hidden_size=16)
    seq = _depth_td([2, 5])
    seq["is_init"][:, 0] = True
    seq["is_init"][0, 3] = True  # env 0 resets mid-sequence
    seq["depth_gru_state"] = torch.zeros(2, 5, 1, 16)
    with set_recurrent_mode(True):
        full = enc(seq.clone())
    state = torch.randn(2, 1, 16)  # any stale state: is_init at t=0 must zero it
    latents = []
    for t in range(5):
        step = seq[:, t].clone()
        step["depth_gru_state"] = state
        step = enc(step)
        latents.append(step["depth_latent"])
        state = step["next", "depth_gru_state"]
    torch.testing.assert_close(full["depth_latent"], torch.stack(latents, 1), atol=1e-5, rtol=1e-5)


def test_depth_backbone_codes_the_same_with_and_without_gradients():
    backbone = DepthBackbone()
    depth, proprio = torch.rand(4, 1, 58, 87), torch.randn(4, 48)
    with torch.no_grad():
        inference = backbone(depth, proprio)
    assert torch.equal(inference, backbone(depth, proprio).detach())
