"""The parkour evaluation per terrain type x row, and the edge violations it counts."""

import pytest
import torch
from torchrl.envs import TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval import (
    evaluate_locomotion,
    evaluate_parkour,
    parkour_env_kwargs,
    parkour_table,
    plot_parkour,
    zero_action_policy,
)
from parkour_torchrl.eval.terrain_eval import summarize_by_tile, summarize_by_type, type_table
from parkour_torchrl.modules.teacher import teacher_env_transforms

GRID = {"num_rows": 2, "num_cols": 6}
FLAT = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}


def _factory(**kwargs):
    return lambda: TransformedEnv(ParkourEnv(num_threads=1, seed=0, **kwargs), teacher_env_transforms(noise=False))


def test_every_tile_of_the_grid_is_evaluated_with_per_tile_envs(tmp_path):
    kwargs = parkour_env_kwargs({"terrain": GRID, "episode_length_s": 10.0, "random_initial_episode_length": True},
                                per_tile=2, seconds=0.3)
    assert kwargs["num_envs"] == 24 and kwargs["random_initial_episode_length"] is False
    result = evaluate_parkour(_factory(**kwargs), zero_action_policy(), seconds=0.3)
    tiles = result["by_tile"]
    assert [(t["terrain_type"], t["row"]) for t in tiles] == [
        (kind, row) for kind in ("box", "step", "gap", "hurdle", "pads", "flat") for row in (0, 1)]
    assert all(t["num_envs"] == 2 for t in tiles)
    # standing robots: no goal, no fall, about no forward speed
    assert all(t["goals_reached"] == 0 and t["fall_fraction"] == 0 and abs(t["mean_speed"]) < 0.3 for t in tiles)
    table = parkour_table({"zero actions": result})
    assert table.count("\n") == 2 + 12 - 1 and "| pads | 1 | zero actions | 2 | 0.00 | 0% |" in table
    assert plot_parkour({"zero actions": result, "again": result}, tmp_path / "p.png").stat().st_size > 0
    # each type over its rows, with intervals a user can compare between policies
    assert list(result["by_type"]) == ["box", "step", "gap", "hurdle", "pads", "flat"]
    assert all(s["num_envs"] == 4 and s["fall_interval"][0] == 0 for s in result["by_type"].values())


def test_per_type_summaries_pool_the_rows_and_separate_an_ablation_only_where_it_differs():
    pads = ["pads"] * 40
    per_env = {"terrain_type": pads + ["box"] * 40, "goals_reached": [2] * 40 + [1] * 40,
               "fell": [i < 12 for i in range(40)] + [i < 2 for i in range(40)]}
    ablated = dict(per_env, fell=[i < 28 for i in range(40)] + [i < 3 for i in range(40)])
    seen, blind = summarize_by_type(per_env), summarize_by_type(ablated)
    assert seen["pads"]["fall_fraction"] == 0.3 and blind["pads"]["fall_fraction"] == 0.7
    # 12/40 against 28/40: the Wilson intervals part; 2/40 against 3/40 on the box: they overlap
    assert seen["pads"]["fall_interval"][1] < blind["pads"]["fall_interval"][0]
    assert seen["box"]["fall_interval"][1] > blind["box"]["fall_interval"][0]
    table = type_table({"policy": {"by_type": seen}, "policy, flat scandots": {"by_type": blind}})
    assert table.splitlines()[2].startswith("| pads | policy | 40 | 2.00 (2.00-2.00) | 30% (")
    assert table.splitlines()[3].startswith("| pads | policy, flat scandots | 40 |")


def test_summaries_per_tile_average_each_tile_alone():
    per_env = {"terrain_type": ["gap", "gap", "gap", "box"], "terrain_row": [1, 0, 1, 0],
               "goals_reached": [2, 5, 4, 1], "fell": [True, False, False, False], "edge_violations": [6, 0, 2, 1],
               "forward_distance": [1.0, 4.0, 3.0, 0.5], "time_survived": [2.0, 10.0, 10.0, 10.0]}
    tiles = summarize_by_tile(per_env)
    assert [(t["terrain_type"], t["row"], t["num_envs"]) for t in tiles] == [("gap", 0, 1), ("gap", 1, 2), ("box", 0, 1)]
    gap1 = tiles[1]
    assert gap1["goals_reached"] == 3.0 and gap1["fall_fraction"] == 0.5 and gap1["edge_violations"] == 4.0
    assert gap1["mean_speed"] == pytest.approx((1.0 / 2.0 + 3.0 / 10.0) / 2)


def test_edge_violations_count_the_feet_in_contact_on_edge_cells_while_the_episode_runs(monkeypatch):
    # on flat ground no cell is an edge; with every cell marked one, each foot in contact counts once a step
    contacts = []

    def count(step):
        contacts.append((step.diagnostics["foot_contact_filtered"].sum(-1).cpu() * step.active).clone())

    make_env = _factory(num_envs=2, terrain=FLAT)
    flat = evaluate_locomotion(make_env, zero_action_policy(), seconds=0.5, observer=count)
    assert flat["per_env"]["edge_violations"] == [0, 0]
    expected = torch.stack(contacts).sum(0)
    assert (expected > 20).all()  # standing: most of the 4 feet x 25 steps are in contact

    def all_edges():
        env = make_env()
        base = env.base_env
        base.terrain.edge_mask = torch.ones_like(base.terrain.edge_mask)
        return env

    edges = evaluate_locomotion(all_edges, zero_action_policy(), seconds=0.5)
    assert edges["per_env"]["edge_violations"] == expected.tolist()
    assert edges["mean"]["edge_violations"] == pytest.approx(expected.double().mean().item())


def test_per_tile_must_be_a_positive_integer():
    with pytest.raises(ConfigError, match="^per_tile must be an integer >= 1, got 0"):
        parkour_env_kwargs({"terrain": GRID}, per_tile=0)


def test_the_heat_map_has_x_labels_colour_bars_and_no_negative_zero():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from parkour_torchrl.eval.terrain_eval import PARKOUR_METRICS, _parkour_figure

    def tiles(speed):
        return {"by_tile": [{"terrain_type": t, "row": r, "num_envs": 1, "goals_reached": 0.0, "fall_fraction": 0.0,
                             "edge_violations": 0.0, "mean_speed": speed} for t in ("gap", "flat") for r in (0, 1)]}

    fig = _parkour_figure(plt, {"policy": tiles(0.3), "zero actions": tiles(-0.004)})  # standing still: -0.004 m/s
    try:
        heat_maps = [ax for ax in fig.axes if ax.get_title()]
        assert len(heat_maps) == 2 * len(PARKOUR_METRICS)
        assert len(fig.axes) == 2 * len(heat_maps)  # a colour bar beside each
        bottom = [ax for ax in heat_maps if ax.get_title().startswith("zero actions")]
        assert all(ax.get_xlabel() == "terrain type" for ax in bottom)
        texts = [t.get_text() for ax in heat_maps for t in ax.texts]
        assert "0.00" in texts and not any(t.startswith("-0.0") and float(t) == 0 for t in texts)
    finally:
        plt.close(fig)
