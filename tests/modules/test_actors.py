import pytest
import torch
from tensordict import TensorDict

from parkour_torchrl.modules import (
    ACTOR_NAMES,
    MOE_AUX_LOSS_KEY,
    MOE_GATES_KEY,
    MOE_NOISE_KEY,
    MoEActorNet,
    SparseMoE,
    count_parameters,
    make_actor,
    make_actor_net,
    replay_routing_noise,
)

# Paper Table I, in millions at one decimal: (total, active).
TABLE_I = {
    "moe": (1.6, 0.8),
    "mlp_small": (0.2, 0.2),
    "mlp_medium": (0.5, 0.5),
    "mlp_large": (0.8, 0.8),
    "mlp_xl": (1.6, 1.6),
}


@pytest.mark.parametrize("name", ACTOR_NAMES)
def test_parameter_counts_round_to_table_i(name):
    total, active = count_parameters(make_actor_net(name))
    assert (round(total / 1e6, 1), round(active / 1e6, 1)) == TABLE_I[name]


def test_moe_actor_layout_and_exact_counts():
    net = make_actor_net("moe")
    assert isinstance(net.moe, SparseMoE)
    assert (net.moe.in_features, net.moe.out_features, net.moe.num_experts, net.moe.top_k) == (256, 256, 16, 4)
    total, active = count_parameters(net)
    expert = 256 * 256 + 256
    assert total - active == 12 * expert
    assert total == 591 * 512 + 512 + 512 * 256 + 256 + 16 * expert + 2 * 256 * 16 + 256 * 256 + 256 + 256 * 12 + 12


@pytest.mark.parametrize("name", ACTOR_NAMES)
def test_nets_map_591_to_12(name):
    net = make_actor_net(name)
    out = net(torch.randn(5, 591))
    loc = out[0] if isinstance(out, tuple) else out
    assert loc.shape == (5, 12)


def test_make_actor_net_accepts_hydra_style_config():
    cfg = dict(name="moe", num_experts=8, top_k=2, importance_weight=0.1, load_weight=0.0,
               noisy_gating=True, noise_activation="softmax")
    net = make_actor_net(**cfg)
    assert net.moe.num_experts == 8 and net.moe.noise_activation == "softmax"


def test_bad_names_and_kwargs_raise():
    with pytest.raises(ValueError, match="mlp_huge"):
        make_actor_net("mlp_huge")
    with pytest.raises(ValueError, match="top_k"):
        make_actor_net("mlp_small", top_k=4)
    with pytest.raises(ValueError, match="expertz"):
        make_actor_net("moe", expertz=3)
    with pytest.raises(ValueError, match="in_features=591"):
        make_actor_net("moe")(torch.randn(2, 590))


def test_mlp_actor_writes_only_loc_and_concatenates_in_keys():
    actor = make_actor("mlp_small", in_keys=["a", "b"], in_features=10)
    td = TensorDict({"a": torch.randn(3, 4), "b": torch.randn(3, 6)}, [3])
    out = actor(td)
    assert set(out.keys()) == {"a", "b", "loc"}
    net = actor.module
    torch.testing.assert_close(out["loc"], net(torch.cat([td["a"], td["b"]], -1)))


def test_moe_actor_keys_and_shapes():
    actor = make_actor("moe", in_keys=["p", ("obs", "q")], in_features=591)
    td = TensorDict({"p": torch.randn(2, 3, 91), "obs": {"q": torch.randn(2, 3, 500)}}, [2, 3])
    out = actor(td)
    assert out["loc"].shape == (2, 3, 12)
    assert out[MOE_GATES_KEY].shape == (2, 3, 16) and out[MOE_NOISE_KEY].shape == (2, 3, 16)
    aux = out[MOE_AUX_LOSS_KEY]
    assert aux.shape == (2, 3) and torch.all(aux == aux.flatten()[0])
    assert ((out[MOE_GATES_KEY] > 0).sum(-1) == 4).all()
    x = torch.cat([td["p"], td["obs", "q"]], -1)
    loc, gates, _, _ = actor.net(x, noise=out[MOE_NOISE_KEY])
    torch.testing.assert_close(out["loc"], loc)


def test_moe_actor_eval_writes_zero_noise_and_is_deterministic():
    actor = make_actor("moe").eval()
    td = TensorDict({"actor_input": torch.randn(4, 591)}, [4])
    a, b = actor(td.clone()), actor(td.clone())
    assert torch.count_nonzero(a[MOE_NOISE_KEY]) == 0
    assert torch.equal(a["loc"], b["loc"])


def test_recorded_noise_replay_reproduces_collection():
    torch.manual_seed(0)
    actor = make_actor("moe")
    with torch.no_grad():
        actor.net.moe.w_gate.normal_(0, 0.05)
    collected = actor(TensorDict({"actor_input": torch.randn(64, 591)}, [64]))
    # Without replay, a fresh noise sample is drawn even though the key is present.
    fresh = actor(collected.clone())
    assert not torch.equal(fresh[MOE_GATES_KEY], collected[MOE_GATES_KEY])
    with replay_routing_noise(torch.nn.ModuleList([actor])):
        assert actor.replay_noise
        replayed = actor(collected.clone())
    assert not actor.replay_noise
    assert torch.equal(replayed["loc"], collected["loc"])
    assert torch.equal(replayed[MOE_GATES_KEY], collected[MOE_GATES_KEY])
    assert torch.equal(replayed[MOE_NOISE_KEY], collected[MOE_NOISE_KEY])


def test_replay_errors():
    with pytest.raises(ValueError, match="no MoEActor"):
        with replay_routing_noise(make_actor_net("mlp_small")):
            pass
    actor = make_actor("moe")
    with pytest.raises(ValueError, match="noise"):
        with replay_routing_noise(actor):
            actor(TensorDict({"actor_input": torch.randn(2, 591)}, [2]))


def test_aux_loss_gradient_flows_from_tensordict():
    actor = make_actor("moe")
    with torch.no_grad():
        actor.net.moe.w_gate.normal_(0, 0.05)
    out = actor(TensorDict({"actor_input": torch.randn(32, 591)}, [32]))
    out[MOE_AUX_LOSS_KEY].mean().backward()
    assert actor.net.moe.w_gate.grad.abs().sum() > 0


def test_moe_net_eval_single_sample_matches_batch():
    net = MoEActorNet().eval()
    with torch.no_grad():
        net.moe.w_gate.normal_(0, 0.05)
    x = torch.randn(5, 591)
    batch = net(x)[0]
    single = torch.cat([net(x[i : i + 1])[0] for i in range(5)])
    torch.testing.assert_close(single, batch, atol=1e-5, rtol=1e-5)
