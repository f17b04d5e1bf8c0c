import pytest
import torch
from torchrl.objectives import ClipPPOLoss

from parkour_torchrl.modules.teacher import PHYS_LATENT_KEY
from parkour_torchrl.objectives import TeacherPPOLoss, total_loss


def _loss(model, **kwargs):
    return TeacherPPOLoss(
        model.policy, model.critic,
        history_encoder=model.history_encoder, velocity_estimator=model.velocity_estimator, **kwargs,
    )


def _grads(module):
    return [p.grad for p in module.parameters()]


@pytest.mark.parametrize("fixture, expected_extra", [("moe_batch", {"loss_moe_aux"}), ("mlp_batch", set())])
def test_loss_terms_are_finite_and_present(request, fixture, expected_extra):
    model, batch = request.getfixturevalue(fixture)
    out = _loss(model)(batch.reshape(-1))
    expected = {"loss_objective", "loss_critic", "loss_entropy", "loss_roa", "loss_velocity"} | expected_extra
    loss_keys = {k for k in out.keys() if k.startswith("loss_")}
    assert loss_keys == expected
    for key in (*expected, "kl", "roa_coeff", "mean_ratio", "entropy"):
        assert out[key].shape == () and torch.isfinite(out[key]), key
    assert {k for k in _loss(model).out_keys if k.startswith("loss_")} == expected


def test_first_epoch_importance_ratio_is_one_with_replayed_routing_noise(moe_batch):
    model, batch = moe_batch
    flat = batch.reshape(-1)
    out = _loss(model)(flat)
    assert float(out["max_ratio"]) == pytest.approx(1.0, abs=1e-5)
    assert float(out["mean_ratio"]) == pytest.approx(1.0, abs=1e-6)
    assert float(out["kl"]) == pytest.approx(0.0, abs=1e-6)
    # Without the replay the gates are re-drawn and the ratio is not 1: the replay matters.
    plain = ClipPPOLoss(model.policy, model.critic, functional=False)(flat)
    assert float(plain["max_ratio"]) > 1.01


def test_moe_aux_loss_trains_the_gate(moe_batch):
    model, batch = moe_batch
    model.zero_grad()
    _loss(model)(batch.reshape(-1))["loss_moe_aux"].backward()
    gate_grads = [p.grad for n, p in model.policy.named_parameters() if "w_gate" in n]
    assert gate_grads and all(g is not None for g in gate_grads)
    assert any(float(g.abs().sum()) > 0 for g in gate_grads)


def test_roa_schedule_and_gradient_path(mlp_batch):
    model, batch = mlp_batch
    flat = batch.reshape(-1)
    loss = _loss(model)
    loss.set_iteration(1000)  # before the ramp: no regularisation
    assert float(loss(flat)["loss_roa"].detach()) == 0.0
    loss.set_iteration(3500)
    out = loss(flat)
    assert float(out["roa_coeff"]) == pytest.approx(0.05)
    model.zero_grad()
    out["loss_roa"].backward()
    # c * ||z_priv - sg(z_hist)||: the privileged encoder moves, the history encoder does not.
    assert all(g is not None and float(g.abs().sum()) > 0 for g in _grads(model.physics_encoder))
    assert all(g is None for g in _grads(model.history_encoder))
    loss.set_iteration(10_000)
    assert float(loss(flat)["roa_coeff"]) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="iteration"):
        loss.set_iteration(-1)


def test_velocity_loss_is_the_estimator_mse_and_trains_only_it(mlp_batch):
    model, batch = mlp_batch
    flat = batch.reshape(-1)
    out = _loss(model)(flat)
    with torch.no_grad():
        est = model.velocity_estimator(flat.clone())["velocity_estimate"][..., :3]
    expected = (est - flat["priv_robot"][..., :3]).pow(2).mean()
    assert float(out["loss_velocity"].detach()) == pytest.approx(float(expected), rel=1e-5)
    model.zero_grad()
    out["loss_velocity"].backward()
    assert all(g is not None for g in _grads(model.velocity_estimator))
    assert all(p.grad is None for p in model.policy.parameters())


def test_total_loss_backpropagates_into_policy_critic_and_encoders(moe_batch):
    model, batch = moe_batch
    model.zero_grad()
    total_loss(_loss(model)(batch.reshape(-1))).backward()
    for name in ("policy", "critic", "velocity_estimator"):
        grads = _grads(getattr(model, name))
        assert any(g is not None and float(g.abs().sum()) > 0 for g in grads), name


def test_roa_needs_the_policy_latent_key(mlp_batch):
    model, batch = mlp_batch
    loss = _loss(model)
    loss.set_keys(phys_latent="not_there")
    with pytest.raises(KeyError):
        loss(batch.reshape(-1))
    loss.set_keys(phys_latent=PHYS_LATENT_KEY)
    with pytest.raises(ValueError, match="roa_max_coeff"):
        _loss(model, roa_max_coeff=-1.0)


def test_a_zero_roa_weight_skips_the_term_with_the_same_gradients(mlp_batch):
    # Before roa_start the history encoder is not run (its term is 0 * ...): the
    # gradients must be those of the term computed and multiplied by zero, to rounding
    # (1e-10 seen on the physics encoder: the graph differs, and with it the order and
    # the buffers in which autograd gathers that encoder's gradient).
    model, batch = mlp_batch
    flat = batch.reshape(-1)
    loss = _loss(model)
    loss.set_iteration(10)
    grads = []
    for active in (False, True):
        loss._roa_active = active
        model.zero_grad()
        out = loss(flat)
        assert float(out["loss_roa"].detach()) == 0.0 and float(out["roa_coeff"]) == 0.0
        total_loss(out).backward()
        grads.append([p.grad.clone() for p in model.policy.parameters() if p.grad is not None])
    assert len(grads[0]) == len(grads[1])
    for skipped, computed in zip(*grads):
        torch.testing.assert_close(skipped, computed, rtol=1e-6, atol=1e-9)


def test_the_roa_switch_follows_the_iteration_set_or_loaded(mlp_batch):
    model, _ = mlp_batch
    loss = _loss(model)
    assert not loss._roa_active
    loss.set_iteration(2500)
    assert loss._roa_active
    fresh = _loss(model)
    fresh.load_state_dict(loss.state_dict())
    assert fresh._roa_active and int(fresh.iteration) == 2500
    assert not _loss(model, roa_max_coeff=0.0, roa_start=0)._roa_active


def test_minibatch_keys_are_what_the_loss_reads(moe_batch):
    model, batch = moe_batch
    loss = _loss(model)
    flat = batch.reshape(-1)
    torch.testing.assert_close(loss(flat.select(*loss.minibatch_keys, strict=True)).exclude("ESS"),
                               loss(flat).exclude("ESS"))
    assert ("next", "reward") not in loss.minibatch_keys and ("moe", "noise") in loss.minibatch_keys
