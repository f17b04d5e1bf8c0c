"""torch.distributed on 2 CPU processes (gloo): the PPO update of 2 ranks against one process, the collectives, a stalled rank."""

import os
import time
from datetime import timedelta

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.teacher import TeacherModel
from parkour_torchrl.objectives import AdaptiveKLLearningRate, TeacherPPOLoss, ppo_update
from parkour_torchrl.utils.distributed import (
    DistributedContext,
    DistributedError,
    all_reduce_mean,
    average_gradients,
    broadcast_module,
    global_mean_std,
    init_distributed,
    on_main_rank,
    parameter_spread,
    rank_seed,
    reduce_metrics,
)
from tests.objectives.conftest import collect_batch

WORLD = 2


def _join(rank: int, store_file: str, timeout_s: float = 60.0) -> None:
    torch.set_num_threads(1)
    store = dist.FileStore(store_file, WORLD)
    dist.init_process_group("gloo", store=store, rank=rank, world_size=WORLD, timeout=timedelta(seconds=timeout_s))


def _loss_and_optimizers(model: TeacherModel):
    loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                          velocity_estimator=model.velocity_estimator)
    optimizer = torch.optim.Adam(model.actor_critic_parameters(), lr=2e-4)
    velocity = torch.optim.Adam(model.velocity_estimator.parameters(), lr=1e-4)
    return loss, optimizer, velocity


def _update(model: TeacherModel, batch, distributed: bool):
    loss, optimizer, velocity = _loss_and_optimizers(model)
    kl_lr = AdaptiveKLLearningRate(optimizer, distributed=distributed)
    # One minibatch per epoch: every rank's minibatch is its whole share, so the
    # union of the ranks' minibatches is the one process's (more minibatches would
    # draw other unions). Two epochs: the second one's KL moves the learning rate.
    return ppo_update(batch.reshape(-1), loss, optimizer, epochs=2, num_minibatches=1, kl_lr=kl_lr,
                      extra_optimizers={"velocity": velocity}, distributed=distributed)


def _update_on_two_ranks(rank: int, data_file: str) -> dict:
    data = torch.load(data_file, weights_only=False)
    model = TeacherModel.from_config(data["config"])
    model.load_state_dict(data["state"])
    share = data["batch"].shape[0] // WORLD  # (envs, time): each rank its own envs
    stats = _update(model, data["batch"][rank * share:(rank + 1) * share].clone(), distributed=True)
    return {"state": model.state_dict(), "stats": stats, "spread": parameter_spread(model)}


def _three_iterations_on_two_ranks(rank: int, data_file: str) -> list[float]:
    """The spread of the parameters over the ranks after each of 3 updates of 2 epochs x 2 minibatches."""
    data = torch.load(data_file, weights_only=False)
    model = TeacherModel.from_config(data["config"])
    model.load_state_dict(data["state"])
    loss, optimizer, velocity = _loss_and_optimizers(model)
    kl_lr = AdaptiveKLLearningRate(optimizer, distributed=True)
    torch.manual_seed(rank_seed(0, rank))  # each rank its own minibatch draws, as in the recipe
    share = data["batch"].shape[0] // WORLD
    spreads = []
    for _ in range(3):
        ppo_update(data["batch"][rank * share:(rank + 1) * share].clone().reshape(-1), loss, optimizer, epochs=2,
                   num_minibatches=2, kl_lr=kl_lr, extra_optimizers={"velocity": velocity}, distributed=True)
        spreads.append(parameter_spread(model))
    return spreads


def _collectives(rank: int) -> dict:
    out = {}
    values = torch.arange(4.0) + 4 * rank  # the ranks hold 0..3 and 4..7
    mean, std = global_mean_std(values)
    out["mean_std"] = (float(mean), float(std))
    out["kl"] = float(all_reduce_mean(torch.tensor(0.01 * (rank + 1))))
    out["metrics"] = reduce_metrics({"rollout/reward": float(rank), "episode/count": 1.0 + rank,
                                     "terrain/max_level": float(3 * rank), "time/steps_per_s": 100.0,
                                     **({"episode/return": 2.0} if rank else {})})
    torch.manual_seed(rank)
    net = torch.nn.Linear(3, 2)  # other initial weights on each rank
    out["spread_before"] = parameter_spread(net)
    broadcast_module(net)
    out["spread_after"] = parameter_spread(net)
    # an expert with a gradient on rank 1 alone: averaged with rank 0's zero; one on neither keeps none
    used, unused, half = (torch.nn.Parameter(torch.zeros(2)) for _ in range(3))
    half.grad = torch.full((2,), 4.0) if rank == 1 else None
    used.grad = torch.full((2,), float(rank))
    average_gradients([used, unused, half])
    out["grads"] = (used.grad.tolist(), unused.grad, half.grad.tolist())
    try:
        on_main_rank(lambda: (_ for _ in ()).throw(ConfigError("refused on rank 0")))
    except ConfigError as err:
        out["refusal"] = str(err)
    return out


def _after_rank_1_died(rank: int) -> dict:
    dist.barrier()
    if rank == 1:
        os._exit(0)  # dies without a word, as a crashed or killed rank does
    time.sleep(0.5)
    start = time.monotonic()
    p = torch.nn.Parameter(torch.zeros(2))
    p.grad = torch.ones(2)
    try:
        average_gradients([p])
        message = "no error"
    except DistributedError as err:
        message = str(err)
    return {"elapsed": time.monotonic() - start, "message": message}


def _worker(rank, store_file, tmp, data_file):
    _join(rank, store_file)
    out = {"update": _update_on_two_ranks(rank, data_file), "collectives": _collectives(rank),
           "three_iterations": _three_iterations_on_two_ranks(rank, data_file)}
    torch.save(out, os.path.join(tmp, f"rank{rank}.pt"))  # before rank 1 dies
    out["died"] = _after_rank_1_died(rank)
    torch.save(out, os.path.join(tmp, f"rank{rank}.pt"))


@pytest.fixture(scope="module")
def two_ranks(tmp_path_factory):
    """One launch of 2 gloo ranks for all the tests below (each launch costs the imports, ~10-20 s here)."""
    tmp_path = tmp_path_factory.mktemp("two_ranks")
    model, batch = collect_batch("mlp_small")  # 16 envs x 8 steps, advantages computed
    data_file = tmp_path / "data.pt"
    torch.save({"config": model.config, "state": model.state_dict(), "batch": batch}, data_file)
    mp.start_processes(_worker, args=(str(tmp_path / "store"), str(tmp_path), str(data_file)), nprocs=WORLD,
                       join=True, start_method="spawn")
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in range(WORLD)]
    return model, batch, ranks


def test_two_ranks_take_the_update_of_one_process_on_their_concatenated_batch(two_ranks):
    model, batch, ranks = two_ranks
    ranks = [r["update"] for r in ranks]
    single = TeacherModel.from_config(model.config)
    single.load_state_dict(model.state_dict())
    stats = _update(single, batch.clone(), distributed=False)

    assert ranks[0]["spread"] == ranks[1]["spread"] == 0.0
    for name, value in single.state_dict().items():
        assert torch.equal(ranks[0]["state"][name], ranks[1]["state"][name]), name  # identical on both ranks
        # float32 sums in another order (two means of 64 rows against one of 128), then Adam
        torch.testing.assert_close(ranks[0]["state"][name], value, rtol=1e-5, atol=1e-6, msg=name)
    moved = max((ranks[0]["state"][n] - v).abs().max().item() for n, v in model.state_dict().items())
    assert moved > 1e-5  # the update did move the weights, so the comparison above is not vacuous
    assert ranks[0]["stats"]["lr"] == ranks[1]["stats"]["lr"] == pytest.approx(stats["lr"])
    assert ranks[0]["stats"]["grad_norm"] == pytest.approx(stats["grad_norm"], rel=1e-4)


def test_parameters_stay_identical_over_three_updates_of_other_minibatches_per_rank(two_ranks):
    for out in two_ranks[2]:
        assert out["three_iterations"] == [0.0, 0.0, 0.0]


def test_collectives_agree_on_every_rank(two_ranks):
    everything = torch.arange(8.0)
    for out in (r["collectives"] for r in two_ranks[2]):
        assert out["mean_std"] == pytest.approx((float(everything.mean()), float(everything.std())))
        assert out["kl"] == pytest.approx(0.015)
        assert out["metrics"] == {"rollout/reward": 0.5, "episode/count": 3.0, "terrain/max_level": 3.0,
                                  "time/steps_per_s": 200.0, "episode/return": 2.0}
        assert out["spread_before"] > 0 and out["spread_after"] == 0.0
        assert out["grads"] == ([0.5, 0.5], None, [2.0, 2.0])
        assert out["refusal"] == "refused on rank 0"


def test_a_rank_that_died_ends_the_next_collective_with_a_message(two_ranks):
    died = two_ranks[2][0]["died"]
    assert died["elapsed"] < 30  # the 60 s timeout of _join was not needed: gloo sees the closed socket
    assert died["message"].startswith("rank 0 of 2: all-reduce of which parameters have gradients failed (")
    assert died["message"].endswith("another rank died or stalled past distributed.timeout_s, see its output")


def _stalled_worker(rank, store_file, tmp):
    _join(rank, store_file, timeout_s=3.0)
    if rank == 1:
        time.sleep(30)  # stalls past rank 0's timeout; the test ends it
        return
    start = time.monotonic()
    p = torch.nn.Parameter(torch.zeros(2))
    p.grad = torch.ones(2)
    try:
        average_gradients([p])
        message = "no error"
    except DistributedError as err:
        message = str(err)
    with open(os.path.join(tmp, "rank0.txt"), "w") as f:
        f.write(f"{time.monotonic() - start:.1f}\n{message}")


@pytest.mark.slow
def test_a_stalled_rank_ends_the_collective_after_the_timeout(tmp_path):
    context = mp.start_processes(_stalled_worker, args=(str(tmp_path / "store"), str(tmp_path)), nprocs=WORLD,
                                 join=False, start_method="spawn")
    try:
        context.processes[0].join(90)
        assert not context.processes[0].is_alive(), "rank 0 is still waiting for the stalled rank"
    finally:
        for process in context.processes:
            if process.is_alive():
                process.terminate()
            process.join(10)
    elapsed, message = (tmp_path / "rank0.txt").read_text().split("\n", 1)
    assert 2.5 < float(elapsed) < 30
    assert message.startswith("rank 0 of 2: all-reduce of which parameters have gradients failed (")
    assert message.endswith("another rank died or stalled past distributed.timeout_s, see its output")


def test_a_single_process_needs_no_process_group():
    ctx, device = init_distributed(torch.device("cpu"))
    assert ctx == DistributedContext() and not ctx.enabled and ctx.is_main and device == torch.device("cpu")
    with pytest.raises(ConfigError, match="distributed.timeout_s must be a number of seconds > 0, got 0"):
        init_distributed(torch.device("cpu"), timeout_s=0)
    assert rank_seed(3, 0) == 3 and len({rank_seed(3, r) + k for r in range(4) for k in range(3)}) == 12
