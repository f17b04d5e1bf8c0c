"""The expert analysis of eval/experts.py on small MoE layers, actors and ParkourEnvs."""

import math

import pytest
import torch
from torchrl.envs import TransformedEnv

from parkour_torchrl import layout
from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.expert_reports import plot_attribution, plot_gate_series, plot_utilisation
from parkour_torchrl.eval.expert_rollout import record_rollout
from parkour_torchrl.eval.experts import (
    GateRecorder,
    attribution_by_component,
    autocorrelation,
    find_sparse_moe,
    gate_attribution,
    gate_periodicity,
    utilisation_report,
)
from parkour_torchrl.modules import SparseMoE, make_actor_net
from parkour_torchrl.modules.actors import MoEActorNet
from parkour_torchrl.modules.input_grad import InputColumnsGradLinear
from parkour_torchrl.modules.teacher import TRAINED_INPUT_COLUMNS, TeacherModel, teacher_env_transforms


def _small_net(seed=0, **kwargs):
    """A MoEActorNet of width 10 whose router is not zero (a fresh one sends every token to the same experts)."""
    torch.manual_seed(seed)
    net = MoEActorNet(10, 3, hidden=(8, 6), post_hidden=5, num_experts=4, top_k=2, **kwargs)
    with torch.no_grad():
        net.moe.w_gate.normal_(0, 1.0)
    return net.eval()


def test_find_sparse_moe_names_the_layer_and_refuses_modules_without_or_with_several():
    net = _small_net()
    assert find_sparse_moe(net) == ("moe", net.moe)
    assert find_sparse_moe(net.moe) == ("", net.moe)
    with pytest.raises(ConfigError, match="^MLP holds no SparseMoE: the expert analysis needs a MoE actor"):
        find_sparse_moe(make_actor_net("mlp_small"))
    two = torch.nn.ModuleDict({"a": SparseMoE(4, 4, 4, 2), "b": SparseMoE(4, 4, 4, 2)})
    with pytest.raises(ConfigError, match=r"holds 2 SparseMoE layers; pass layer= one of \['a', 'b'\]"):
        find_sparse_moe(two)
    assert find_sparse_moe(two, "b") == ("b", two["b"])
    with pytest.raises(ConfigError, match="^layer must be one of"):
        find_sparse_moe(two, "c")


def test_gate_recorder_keeps_each_calls_gates_and_inputs_and_stops_at_exit():
    net = _small_net()
    x = torch.randn(7, 10)
    with GateRecorder(net) as rec:
        _, gates, _, _ = net(x)
        net(x[:3])
    assert len(rec.gates) == 2 and torch.equal(rec.gates[0], gates)
    assert torch.equal(rec.inputs[0], x) and torch.equal(rec.moe_inputs[0], net.pre(x))
    assert rec.gates[1].shape == (3, 4)
    net(x)
    assert len(rec.gates) == 2  # the hooks are gone


def test_utilisation_counts_tokens_per_expert_overall_and_per_group():
    gates = torch.tensor([[0.6, 0.4, 0.0, 0.0], [0.5, 0.0, 0.5, 0.0], [0.0, 0.3, 0.7, 0.0], [0.9, 0.1, 0.0, 0.0]])
    u = utilisation_report(gates, ["flat", "box", "box", "flat"])
    overall = u["overall"]
    assert overall["tokens"] == 4
    assert overall["selection_rate"] == pytest.approx([0.75, 0.75, 0.5, 0.0])
    assert overall["token_share"] == pytest.approx([0.375, 0.375, 0.25, 0.0])
    assert overall["gate_share"] == pytest.approx([2.0 / 4, 0.8 / 4, 1.2 / 4, 0.0])
    assert overall["nearly_dead"] == [3]
    assert u["by_group"]["flat"]["selection_rate"] == pytest.approx([1.0, 1.0, 0.0, 0.0])
    assert u["by_group"]["box"]["selection_rate"] == pytest.approx([0.5, 0.5, 1.0, 0.0])
    assert list(u["by_group"]) == ["flat", "box"]


def test_a_balanced_router_uses_every_expert_and_a_collapsed_one_only_its_k():
    moe = SparseMoE(16, 4, num_experts=8, top_k=2).eval()
    x = torch.randn(4000, 16)
    with torch.no_grad():
        moe.w_gate.normal_()
        balanced = utilisation_report(moe(x)[1])["overall"]
        moe.w_gate.zero_()  # a zero router: every token's top-2 are the same two experts
        collapsed = utilisation_report(moe(x)[1])["overall"]
    assert balanced["effective_experts"] > 7.5 and balanced["nearly_dead"] == [] and balanced["load_cv_squared"] < 0.1
    assert collapsed["effective_experts"] == pytest.approx(2.0)
    assert len(collapsed["nearly_dead"]) == 6 and sum(collapsed["selection_rate"]) == pytest.approx(2.0)


def test_utilisation_refuses_groups_of_the_wrong_length():
    with pytest.raises(ConfigError, match=r"^groups must give one label per token \(2\), got 3"):
        utilisation_report(torch.ones(2, 4), ["a", "b", "c"])


def _per_token_jacobians(net, x):
    """The Jacobians of the gates and of the clean router softmax, token by token, by torch.autograd.functional."""
    def gates(row):
        return net(row[None])[1][0]

    def probs(row):
        return torch.softmax(net.pre(row[None]) @ net.moe.w_gate, -1)[0]

    jac = torch.autograd.functional.jacobian
    return torch.stack([jac(gates, r) for r in x]), torch.stack([jac(probs, r) for r in x])


def test_attribution_is_the_mean_absolute_jacobian_over_the_tokens_that_select_each_expert():
    net = _small_net()
    x = torch.randn(40, 10)
    gate_jac, prob_jac = _per_token_jacobians(net, x)  # (tokens, experts, columns)
    selected = (net(x)[1] > 0).double()
    out = gate_attribution(net, x, targets=("gate", "prob", "logit"), batch_size=16)
    expected_gate = (selected[..., None] * gate_jac.abs().double()).sum(0) / selected.sum(0)[:, None]
    assert torch.tensor(out["gate"]["per_column"]) == pytest.approx(expected_gate.float(), abs=1e-6)
    assert out["gate"]["tokens"] == selected.sum(0).long().tolist()
    assert torch.tensor(out["prob"]["per_column"]) == pytest.approx(prob_jac.abs().mean(0), abs=1e-6)
    assert out["prob"]["tokens"] == [40] * 4 and out["num_tokens"] == 40
    assert torch.tensor(out["logit"]["per_column"]).abs().sum() > 0


def test_an_expert_no_token_selects_has_no_gate_attribution():
    torch.manual_seed(0)
    moe = SparseMoE(5, 3, num_experts=4, top_k=2).eval()
    x = torch.randn(30, 5)
    x[:, 0] = 1.0
    with torch.no_grad():
        moe.w_gate.normal_(0, 0.1)
        moe.w_gate[:, 3] = 0.0
        moe.w_gate[0, 3] = -100.0  # expert 3's logit is -100 for every token: never in the top 2
    out = gate_attribution(moe, x, targets=("gate", "prob"))
    assert (moe(x)[1][:, 3] == 0).all()
    assert out["gate"]["tokens"][3] == 0 and all(math.isnan(v) for v in out["gate"]["per_column"][3])
    assert not any(math.isnan(v) for v in out["prob"]["per_column"][3])


def test_attribution_reaches_every_column_of_the_teachers_gradient_limited_actor():
    torch.manual_seed(1)
    full = make_actor_net("moe")
    limited = make_actor_net("moe", input_grad_columns=TRAINED_INPUT_COLUMNS)
    limited.load_state_dict(full.state_dict())
    router = torch.randn(full.moe.w_gate.shape, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        for net in (full, limited):
            net.moe.w_gate.copy_(router)
    x = torch.randn(12, layout.ACTOR_INPUT_DIM)
    a, b = (gate_attribution(net, x, targets=("prob",))["prob"]["per_column"] for net in (full, limited))
    assert torch.tensor(a) == pytest.approx(torch.tensor(b), rel=1e-5, abs=1e-9)
    assert min(attribution_by_component(b)["proprio"]) > 0  # an observation column, outside the 52 trained ones
    (first,) = [m for m in limited.modules() if isinstance(m, InputColumnsGradLinear)]
    assert first.grad_columns == slice(TRAINED_INPUT_COLUMNS.start, TRAINED_INPUT_COLUMNS.stop)  # as it was


def test_attribution_leaves_the_module_as_it_found_it():
    net = _small_net().train()
    x = torch.randn(5, 10)
    gate_attribution(net, x)
    assert net.training and all(p.requires_grad and p.grad is None for p in net.parameters())
    with pytest.raises(ConfigError, match="^targets must be a non-empty list of"):
        gate_attribution(net, x, targets=("weight",))
    with pytest.raises(ConfigError, match=r"^inputs must be \(tokens, width\)"):
        gate_attribution(net, x[0])


def test_attribution_by_component_averages_the_columns_of_each_part_of_the_actor_input():
    per_column = torch.zeros(2, layout.ACTOR_INPUT_DIM)
    per_column[0, layout.actor_input_slice("heading")] = torch.tensor([1.0, 3.0])
    per_column[1, layout.actor_input_slice("proprio_history")] = 4.0
    table = attribution_by_component(per_column)
    assert list(table) == [name for name, _ in layout.ACTOR_INPUT_LAYOUT]
    assert table["heading"] == [2.0, 0.0] and table["proprio_history"] == [0.0, 4.0] and table["proprio"] == [0, 0]
    with pytest.raises(ConfigError, match="the components span 591 columns but the attribution has 10"):
        attribution_by_component(torch.zeros(2, 10))


def test_periodicity_finds_the_gait_period_and_which_gates_follow_it():
    torch.manual_seed(0)
    steps, period = 400, 16
    t = torch.arange(steps, dtype=torch.float64)
    phase = 2 * torch.pi * t / period
    # a trot: diagonal pairs in anti-phase
    pair = (t % period) < period / 2
    feet = torch.stack([pair, ~pair, ~pair, pair], -1)
    gates = torch.stack([0.5 + 0.5 * torch.cos(phase), torch.rand(steps), torch.full((steps,), 0.25)], -1)
    p = gate_periodicity(gates, feet, dt=0.02)
    assert p["gait_period_steps"] == period and p["gait_period_s"] == pytest.approx(0.32)
    assert p["acf_at_gait_period"][0] > 0.9 and abs(p["acf_at_gait_period"][1]) < p["significance"] * 1.5
    assert p["acf_at_gait_period"][2] == 0.0 and p["peak_lag_steps"][0] == period


def test_periodicity_ignores_steps_after_each_envs_end():
    t = torch.arange(200, dtype=torch.float64)
    wave = torch.cos(2 * torch.pi * t / 20)
    gates = torch.stack([wave, wave], 1)[..., None]  # (T, 2 envs, 1)
    valid = torch.ones(200, 2, dtype=torch.bool)
    valid[120:, 1] = False
    garbage = gates.clone()
    garbage[120:, 1] = torch.rand(80, 1, dtype=torch.float64)
    a = autocorrelation(gates, 30, valid)
    b = autocorrelation(garbage, 30, valid)
    assert torch.equal(a, b) and a[20, 0] > 0.85


@pytest.fixture(scope="module")
def teacher():
    torch.manual_seed(0)
    model = TeacherModel("moe")
    with torch.no_grad():
        model.actor.net.moe.w_gate.normal_(0, 0.1)  # a trained-looking router: the tokens spread over the experts
    return model


def _env(num_envs=2, **kwargs):
    return TransformedEnv(ParkourEnv(num_envs=num_envs, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0,
                                     **kwargs), teacher_env_transforms(noise=False))


def test_record_rollout_keeps_the_gates_the_policy_used_and_the_raw_foot_contacts(teacher):
    env = _env()
    rec = record_rollout(env, teacher.policy, teacher.actor.net, steps=12, seed=0)
    env.close()
    assert rec["gates"].shape == (12, 2, 16) and rec["inputs"].shape == (12, 2, layout.ACTOR_INPUT_DIM)
    assert rec["moe_inputs"].shape == (12, 2, 256) and rec["contacts"].dtype == torch.bool
    assert rec["terrain_type"] == ["box", "hurdle"] and rec["dt"] == pytest.approx(0.02) and rec["valid"].all()
    assert rec["foot_pos"].shape == (12, 2, 4, 3) and rec["goal_index"].shape == (12, 2) and not rec["fell"].any()
    # the feet hang below the base, about a leg's length down
    drop = rec["base_pos"][..., None, 2] - rec["foot_pos"][..., 2]
    assert ((drop > 0.1) & (drop < 0.45)).all()
    # the recorded inputs give the recorded gates again (to float rounding: other batch sizes)
    with torch.no_grad():
        replayed = teacher.actor.net.eval()(rec["inputs"].reshape(-1, layout.ACTOR_INPUT_DIM))[1]
    assert torch.allclose(replayed, rec["gates"].reshape(-1, 16), atol=1e-6)
    assert torch.equal(replayed > 0, rec["gates"].reshape(-1, 16) > 0)
    # EP's observed contact is the raw contact of this step or the previous one (filtered):
    # inputs[t + 1] holds the observation after step t, contacts[t] the raw contact of step t
    column = layout.actor_input_slice("proprio").start + layout.proprio_slice("foot_contact").start
    observed = (rec["inputs"][1:, :, column : column + 4] + 0.5).bool()  # after steps 0..10
    raw = rec["contacts"]
    assert torch.equal(observed[1:], raw[1:11] | raw[0:10]) and raw.any()


def test_record_rollout_stops_counting_an_env_after_its_end(teacher):
    env = _env(max_roll=0.05)  # any small tilt ends the episode
    rec = record_rollout(env, teacher.policy, teacher.actor.net, steps=30, keep_inputs=False)
    env.close()
    valid = rec["valid"]
    assert "inputs" not in rec and not valid.all() and valid[0].all()
    assert (valid.int().diff(dim=0) <= 0).all()  # a prefix per env
    assert torch.equal(rec["fell"], ~valid[-1])  # ended by the tilt: a fall


def test_record_rollout_refuses_a_policy_that_runs_the_moe_twice_a_step(teacher):
    def twice(td):
        teacher.policy(td.clone())
        return teacher.policy(td)

    env = _env()
    with pytest.raises(ConfigError, match="ran the hooked MoE 2 times in a step"):
        record_rollout(env, twice, teacher.actor.net, steps=2)
    env.close()
    with pytest.raises(ConfigError, match="^steps must be an integer >= 1, got 0"):
        record_rollout(_env(), teacher.policy, teacher.actor.net, steps=0)


def test_the_plots_write_pngs(tmp_path):
    gates = torch.softmax(torch.randn(60, 4), -1)
    u = utilisation_report(gates, ["a"] * 30 + ["b"] * 30)
    paths = [
        plot_utilisation(u, tmp_path / "u.png"),
        plot_gate_series(gates, torch.rand(60, 4) > 0.5, 0.02, tmp_path / "g.png", events={"box": 0.4}),
        plot_attribution({"gate": {"proprio": [1.0, float("nan"), 0.5, 0.2], "heading": [0.1, 0.2, 0.3, 0.4]}},
                         tmp_path / "a.png"),
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"



def test_a_gate_without_a_positive_autocorrelation_peak_is_no_periodic_gate():
    # A barely trained MoE (2 iterations): every local maximum of a gate's autocorrelation is negative.
    from parkour_torchrl.eval.expert_reports import periodicity_markdown
    from parkour_torchrl.eval.experts import _first_peak

    lag, value = _first_peak(torch.tensor([1.0, -0.5, -0.2, -0.4, -0.3, -0.5]), 1)
    assert lag is None and math.isnan(value)
    t = torch.arange(200.0)
    feet = (torch.sin(2 * torch.pi * t / 20) > 0).float()[:, None].expand(200, 4)
    p = gate_periodicity(torch.ones(200, 1), feet, 0.02)  # a gate that never changes
    assert p["gait_period_steps"] == 20 and p["peak_lag_steps"] == [None]
    assert "no periodic gate" in periodicity_markdown(p)
