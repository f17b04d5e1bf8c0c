import math

import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl.utils import expert_utilisation, mean_metrics, rollout_metrics, terrain_level_metrics


def test_expert_utilisation_counts_tokens_per_expert():
    gates = torch.zeros(10, 4)
    gates[:, 0] = 0.6  # every token uses expert 0
    gates[:5, 1] = 0.4  # half use expert 1
    gates[5:, 3] = 0.4
    util = expert_utilisation(gates.reshape(2, 5, 4))
    assert util.tolist() == [1.0, 0.5, 0.0, 0.5]
    assert math.isclose(float(util.sum()), 2.0)  # = top_k


def test_expert_utilisation_rejects_scalars():
    with pytest.raises(ValueError, match="expert dimension"):
        expert_utilisation(torch.tensor(1.0))


def test_terrain_level_distribution_sums_to_one():
    m = terrain_level_metrics(torch.tensor([0, 2, 2, 9]), num_levels=10)
    assert m["terrain/mean_level"] == 3.25 and m["terrain/max_level"] == 9
    assert sum(v for k, v in m.items() if k.startswith("terrain/level_")) == pytest.approx(1.0)
    assert m["terrain/level_2"] == 0.5


def _batch(done):
    n = len(done)
    return TensorDict(
        {
            "moe": {"gates": torch.tensor([[1.0, 0.0]] * n)},
            "next": {
                "reward": torch.arange(n, dtype=torch.float32).unsqueeze(-1),
                "reward_terms": {"tracking_goal_vel": torch.ones(n, 1), "torques": -torch.ones(n, 1)},
                "done": torch.tensor(done).unsqueeze(-1),
                "episode_reward": torch.arange(n, dtype=torch.float32).unsqueeze(-1) * 10,
                "step_count": torch.arange(n).unsqueeze(-1) + 1,
            },
        },
        [n],
    )


def test_rollout_metrics_reads_terms_episodes_and_gates():
    m = rollout_metrics(_batch([False, True, False, True]))
    assert m["rollout/reward"] == 1.5
    assert m["reward_terms/tracking_goal_vel"] == 1.0 and m["reward_terms/torques"] == -1.0
    assert m["episode/return"] == 20.0 and m["episode/length"] == 3.0 and m["episode/count"] == 2
    assert m["moe/expert_00"] == 1.0 and m["moe/expert_01"] == 0.0


def test_rollout_metrics_without_finished_episodes_has_no_return():
    m = rollout_metrics(_batch([False, False]))
    assert "episode/return" not in m and m["episode/count"] == 0


def test_mean_metrics_skips_non_finite():
    assert mean_metrics([{"a": torch.tensor(1.0)}, {"a": 2.0, "b": float("inf")}]) == {"a": 1.5}


def test_curriculum_metrics_reads_through_wrappers():
    from types import SimpleNamespace

    from parkour_torchrl.utils import curriculum_metrics

    base = SimpleNamespace(terrain_levels=torch.tensor([1, 1, 3]), terrain=SimpleNamespace(num_rows=5))
    m = curriculum_metrics(SimpleNamespace(base_env=base))
    assert m["terrain/mean_level"] == pytest.approx(5 / 3) and m["terrain/level_4"] == 0.0
    assert curriculum_metrics(SimpleNamespace()) == {}
