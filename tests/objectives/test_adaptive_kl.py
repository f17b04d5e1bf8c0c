import pytest
import torch

from parkour_torchrl.objectives import AdaptiveKLLearningRate


def _opt(lr=2e-4):
    p = torch.nn.Parameter(torch.zeros(1))
    q = torch.nn.Parameter(torch.zeros(1))
    return torch.optim.Adam([{"params": [p]}, {"params": [q], "lr": 5e-4}], lr=lr)


def test_lr_moves_with_kl_and_stays_in_bounds():
    opt = _opt()
    sched = AdaptiveKLLearningRate(opt, param_groups=[0])
    assert sched.step(0.015) == pytest.approx(2e-4)  # within [target/2, 2 target]: unchanged
    assert sched.step(0.05) == pytest.approx(2e-4 / 1.5)
    assert sched.step(0.001) == pytest.approx(2e-4)
    for _ in range(50):
        sched.step(1.0)
    assert sched.lr == pytest.approx(1e-5)
    for _ in range(50):
        sched.step(1e-4)
    assert sched.lr == pytest.approx(1e-2)
    assert opt.param_groups[1]["lr"] == 5e-4  # untouched group
    assert opt.state_dict()["param_groups"][0]["lr"] == pytest.approx(1e-2)  # checkpointed with the optimizer


@pytest.mark.parametrize("kl", [0.0, torch.tensor(0.0), float("nan")])
def test_zero_or_nan_kl_leaves_the_lr_unchanged(kl):
    # rsl_rl's ``kl_mean > 0`` guard: an iteration's first minibatch is measured
    # before any gradient step, so its KL is exactly 0 and must not raise the lr.
    opt = _opt()
    sched = AdaptiveKLLearningRate(opt)
    assert sched.step(kl) == pytest.approx(2e-4)
    assert [g["lr"] for g in opt.param_groups] == [2e-4, 2e-4]
    assert sched.step(1e-12) == pytest.approx(3e-4)  # any positive KL below target/2 still raises it


def test_accepts_tensor_kl():
    sched = AdaptiveKLLearningRate(_opt())
    assert sched.step(torch.tensor(0.1)) == pytest.approx(2e-4 / 1.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"target_kl": 0.0}, "target_kl"), ({"factor": 1.0}, "factor"), ({"min_lr": 1e-2, "max_lr": 1e-3}, "min_lr"),
     ({"param_groups": [3]}, "param_groups")],
)
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AdaptiveKLLearningRate(_opt(), **kwargs)


def test_distributed_alone_moves_as_the_single_process_rule():
    # without a process group the KL average over "all ranks" is this rank's own KL
    plain, dist = AdaptiveKLLearningRate(_opt()), AdaptiveKLLearningRate(_opt(), distributed=True)
    for kl in (0.05, 0.001, 0.0, torch.tensor(0.03)):
        assert dist.step(kl) == plain.step(kl)
    assert dist.distributed and not plain.distributed
