import pytest
import torch

from parkour_torchrl.modules.teacher import example_teacher_observation
from parkour_torchrl.objectives import HistoryEncoderLoss, roa_coefficient


@pytest.mark.parametrize("it, expected", [(0, 0.0), (2000, 0.0), (2300, 0.01), (3500, 0.05), (5000, 0.1), (9000, 0.1)])
def test_roa_coefficient_follows_ep_schedule(it, expected):
    assert float(roa_coefficient(it)) == pytest.approx(expected, abs=1e-7)


def test_roa_coefficient_custom_and_step():
    assert float(roa_coefficient(10, max_coeff=1.0, start=0, ramp=20)) == pytest.approx(0.5)
    assert float(roa_coefficient(5, start=5, ramp=0)) == pytest.approx(0.1)
    assert float(roa_coefficient(4, start=5, ramp=0)) == 0.0
    with pytest.raises(ValueError, match="ramp"):
        roa_coefficient(0, ramp=-1)


def test_history_encoder_loss_trains_only_the_history_encoder():
    from parkour_torchrl.modules.teacher import TeacherModel

    torch.manual_seed(0)
    model = TeacherModel("mlp_small")
    loss_module = HistoryEncoderLoss(model.physics_encoder, model.history_encoder)
    td = example_teacher_observation(32)
    out = loss_module(td)
    with torch.no_grad():
        z_priv = model.physics_encoder(td.clone())["phys_latent"]
        z_hist = model.history_encoder(td.clone())["history_latent"]
    assert float(out["loss_history"].detach()) == pytest.approx(float((z_priv - z_hist).norm(dim=-1).mean()), rel=1e-5)
    out["loss_history"].backward()
    assert all(p.grad is not None for p in model.history_encoder.parameters())
    assert all(p.grad is None for p in model.physics_encoder.parameters())
    # and a few steps of its own optimizer reduce it
    opt = torch.optim.Adam(model.history_encoder.parameters(), lr=1e-3)
    first = float(out["loss_history"].detach())
    for _ in range(30):
        opt.zero_grad()
        loss_module(td)["loss_history"].backward()
        opt.step()
    assert float(loss_module(td)["loss_history"].detach()) < 0.8 * first
