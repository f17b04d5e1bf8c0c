import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl.objectives import (
    AdaptiveKLLearningRate,
    HistoryEncoderLoss,
    TeacherPPOLoss,
    history_encoder_update,
    ppo_update,
)
from parkour_torchrl.objectives.update import minibatches


def test_minibatches_cover_the_batch_once_per_epoch():
    td = TensorDict({"x": torch.arange(12)}, [12])
    mbs = list(minibatches(td, 3, epochs=2))
    assert len(mbs) == 6 and all(m.shape == (4,) for m in mbs)
    for epoch in (mbs[:3], mbs[3:]):
        assert sorted(torch.cat([m["x"] for m in epoch]).tolist()) == list(range(12))


@pytest.mark.parametrize("n, k, match", [(10, 3, "divide"), (10, 0, "num_minibatches")])
def test_minibatches_bad_split(n, k, match):
    with pytest.raises(ValueError, match=match):
        list(minibatches(TensorDict({"x": torch.arange(n)}, [n]), k))


def test_ppo_update_steps_the_optimizer_and_reports(moe_batch):
    model, batch = moe_batch
    model = type(model).from_config(model.config)
    model.load_state_dict(moe_batch[0].state_dict())
    loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                          velocity_estimator=model.velocity_estimator)
    opt = torch.optim.Adam([{"params": model.actor_critic_parameters()},
                            {"params": model.velocity_estimator.parameters()}], lr=2e-4)
    kl = AdaptiveKLLearningRate(opt, param_groups=[0])
    before = [p.detach().clone() for p in model.policy.parameters()]
    stats = ppo_update(batch.reshape(-1), loss, opt, epochs=2, num_minibatches=4, kl_lr=kl)
    assert stats["first_mean_ratio"] == pytest.approx(1.0, abs=1e-6)
    for key in ("loss_objective", "loss_critic", "loss_total", "grad_norm", "lr", "kl", "loss_moe_aux"):
        assert key in stats and torch.isfinite(torch.tensor(stats[key])), key
    assert stats["lr"] == opt.param_groups[0]["lr"]
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))


def test_ppo_update_keeps_the_lr_on_a_minibatch_before_any_step(moe_batch):
    # One epoch of one minibatch: its KL is measured before the only gradient step,
    # so it is exactly 0 and the adaptive lr must not move (it rose x1.5 before the
    # ``kl > 0`` guard).
    model, batch = moe_batch
    model = type(model).from_config(model.config)
    model.load_state_dict(moe_batch[0].state_dict())
    loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                          velocity_estimator=model.velocity_estimator)
    opt = torch.optim.Adam(model.actor_critic_parameters(), lr=2e-4)
    stats = ppo_update(batch.reshape(-1), loss, opt, epochs=1, num_minibatches=1,
                       kl_lr=AdaptiveKLLearningRate(opt))
    assert stats["kl"] == 0.0
    assert stats["lr"] == opt.param_groups[0]["lr"] == 2e-4


def test_history_encoder_update_changes_only_the_history_encoder(mlp_batch):
    model, batch = mlp_batch
    opt = torch.optim.Adam(model.history_encoder.parameters(), lr=1e-3)
    policy_before = [p.detach().clone() for p in model.policy.parameters()]
    hist_before = [p.detach().clone() for p in model.history_encoder.parameters()]
    stats = history_encoder_update(batch.reshape(-1), HistoryEncoderLoss(model.physics_encoder, model.history_encoder), opt)
    assert stats["loss_history"] > 0
    assert all(torch.equal(a, b) for a, b in zip(policy_before, model.policy.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(hist_before, model.history_encoder.parameters()))


class _TwoTermLoss(torch.nn.Module):
    """loss_a trains `a` (gradient 1), loss_b trains `b` (gradient 1000): disjoint, like PPO and the estimator."""

    def __init__(self):
        super().__init__()
        self.a, self.b = torch.nn.Parameter(torch.zeros(1)), torch.nn.Parameter(torch.zeros(1))
        self.seen_advantage = []

    def forward(self, td):
        self.seen_advantage.append(td["advantage"].clone())
        return TensorDict({"loss_a": self.a.sum(), "loss_b": 1000.0 * self.b.sum()}, [])


def test_each_optimizer_clips_its_own_gradient_norm():
    loss = _TwoTermLoss()
    main, extra = torch.optim.SGD([loss.a], lr=1.0), torch.optim.SGD([loss.b], lr=1.0)
    batch = TensorDict({"advantage": torch.randn(8, 1)}, [8])
    stats = ppo_update(batch, loss, main, epochs=1, num_minibatches=1, max_grad_norm=1.0,
                       extra_optimizers={"velocity": extra})
    # Jointly clipped, a's step would shrink to ~1e-3; each on its own norm both move by max_grad_norm.
    assert loss.a.item() == pytest.approx(-1.0) and loss.b.item() == pytest.approx(-1.0)
    assert stats["grad_norm"] == pytest.approx(1.0) and stats["grad_norm_velocity"] == pytest.approx(1000.0)
    assert stats["clipped"] == 0.0


def test_advantages_are_normalised_over_the_whole_batch_not_per_minibatch():
    loss = _TwoTermLoss()
    advantage = torch.cat([torch.full((4, 1), 10.0), torch.full((4, 1), -2.0)])
    batch = TensorDict({"advantage": advantage}, [8])
    torch.manual_seed(0)
    ppo_update(batch, loss, torch.optim.SGD([loss.a, loss.b], lr=0.0), epochs=1, num_minibatches=2)
    seen = torch.cat(loss.seen_advantage)
    expected = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
    assert sorted(seen.flatten().tolist()) == pytest.approx(sorted(expected.flatten().tolist()))
    assert not TeacherPPOLoss.__init__.__kwdefaults__["normalize_advantage"]  # the loss must not redo it per minibatch


def _reference_ppo_update(batch, loss, optimizer, extra, *, epochs, num_minibatches, max_grad_norm, kl_lr):
    """ppo_update written out plainly: whole-batch indexing, every figure read back per minibatch."""
    advantage = batch["advantage"]
    batch["advantage"] = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
    n = batch.shape[0]
    rows = []
    for _ in range(epochs):
        for idx in torch.randperm(n).split(n // num_minibatches):
            out = loss(batch[idx])
            kl_lr.step(float(out["kl"]))
            total = sum(v for k, v in out.items() if k.startswith("loss_"))
            for opt in (optimizer, extra):
                opt.zero_grad(set_to_none=True)
            total.backward()
            norms = [torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], max_grad_norm)
                     for opt in (optimizer, extra)]
            for opt in (optimizer, extra):
                opt.step()
            row = {k: float(v.detach()) for k, v in out.items() if v.numel() == 1}
            row.update(loss_total=float(total.detach()), grad_norm=float(norms[0]), grad_norm_velocity=float(norms[1]),
                       clipped=float(float(norms[0]) > max_grad_norm))
            rows.append(row)
    return {k: sum(r[k] for r in rows) / len(rows) for k in rows[0]}


@pytest.mark.parametrize("iteration", [0, 2500])  # the ROA term off and on
def test_ppo_update_matches_a_plain_reference_loop(moe_batch, iteration):
    runs = []
    for update in ("ppo_update", "reference"):
        model = type(moe_batch[0]).from_config(moe_batch[0].config)
        model.load_state_dict(moe_batch[0].state_dict())
        loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                              velocity_estimator=model.velocity_estimator)
        loss.set_iteration(iteration)
        opt = torch.optim.Adam(model.actor_critic_parameters(), lr=2e-4)
        velocity_opt = torch.optim.Adam(model.velocity_estimator.parameters(), lr=1e-4)
        kl = AdaptiveKLLearningRate(opt)
        batch = moe_batch[1].reshape(-1).clone()
        torch.manual_seed(0)
        if update == "ppo_update":
            stats = ppo_update(batch, loss, opt, epochs=2, num_minibatches=4, max_grad_norm=1.0, kl_lr=kl,
                               extra_optimizers={"velocity": velocity_opt})
        else:
            stats = _reference_ppo_update(batch, loss, opt, velocity_opt, epochs=2, num_minibatches=4,
                                          max_grad_norm=1.0, kl_lr=kl)
        runs.append((model.state_dict(), stats, opt.param_groups[0]["lr"]))
    (params, stats, lr), (ref_params, ref_stats, ref_lr) = runs
    assert lr == ref_lr
    for name, value in ref_params.items():
        torch.testing.assert_close(params[name], value, rtol=1e-6, atol=1e-8, msg=name)
    for name, value in ref_stats.items():
        assert stats[name] == pytest.approx(value, rel=1e-5, abs=1e-8), name
    assert set(stats) == set(ref_stats) | {"lr", "first_mean_ratio", "first_max_ratio"}


def test_distributed_without_a_process_group_is_the_single_process_update(mlp_batch):
    # A one-process run (no torchrun) passes distributed=False; a library user who
    # passes True without a process group must get the same update, bitwise.
    results = []
    for distributed in (False, True):
        model, batch = mlp_batch
        model = type(model).from_config(model.config)
        model.load_state_dict(mlp_batch[0].state_dict())
        loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                              velocity_estimator=model.velocity_estimator)
        opt = torch.optim.Adam(model.actor_critic_parameters(), lr=2e-4)
        torch.manual_seed(0)
        ppo_update(batch.reshape(-1).clone(), loss, opt, epochs=2, num_minibatches=2,
                   kl_lr=AdaptiveKLLearningRate(opt, distributed=distributed), distributed=distributed)
        results.append(model.state_dict())
    for name in results[0]:
        assert torch.equal(results[0][name], results[1][name]), name


def test_distributed_update_refuses_a_per_rank_learning_rate(mlp_batch):
    model, batch = mlp_batch
    loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                          velocity_estimator=model.velocity_estimator)
    opt = torch.optim.Adam(model.actor_critic_parameters(), lr=2e-4)
    with pytest.raises(ValueError, match=r"needs AdaptiveKLLearningRate\(..., distributed=True\)"):
        ppo_update(batch.reshape(-1).clone(), loss, opt, kl_lr=AdaptiveKLLearningRate(opt), distributed=True)
