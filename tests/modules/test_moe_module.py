"""SparseMoE as a first-class TensorDict module (issue 26, item 1)."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules import (
    MoEActor,
    SparseMoE,
    SparseMoEModule,
    aux_loss_keys,
    count_parameters,
    make_actor,
    replay_recorded_noise,
    total_aux_loss,
)


def _randomise(moe: SparseMoE, seed: int = 0) -> SparseMoE:
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        moe.w_gate.copy_(torch.randn(moe.w_gate.shape, generator=gen))
        moe.w_noise.copy_(torch.randn(moe.w_noise.shape, generator=gen))
    return moe


def test_the_issue_keys_work_with_a_batch_shaped_aux_loss():
    module = SparseMoEModule(SparseMoE(16, 16, 8, 2), in_keys=["h"], out_keys=["y", "gates", "aux"])
    td = module(TensorDict(h=torch.randn(4, 3, 16), batch_size=[4, 3]))
    assert td["y"].shape == (4, 3, 16) and td["gates"].shape == (4, 3, 8)
    assert td["aux"].shape == (4, 3)  # fits the tensordict's batch: no "batch dimension mismatch"
    assert td["moe", "noise"].shape == (4, 3, 8)
    _, _, aux = module.moe(td["h"], noise=td["moe", "noise"])
    torch.testing.assert_close(td["aux"].mean(), aux)


def test_two_layers_keep_their_aux_losses_apart_and_sum():
    seq = TensorDictSequential(
        SparseMoEModule(_randomise(SparseMoE(8, 8, 4, 2), 1), in_keys=["x"], out_keys=["h"], prefix="first"),
        SparseMoEModule(_randomise(SparseMoE(8, 2, 4, 1), 2), in_keys=["h"], out_keys=["y"], prefix="second"),
    )
    td = seq(TensorDict(x=torch.randn(64, 8), batch_size=[64]))
    declared = aux_loss_keys(seq)
    assert declared == {"first_aux": ("first", "aux_loss"), "second_aux": ("second", "aux_loss")}
    first, second = td["first", "aux_loss"].mean(), td["second", "aux_loss"].mean()
    assert first > 0 and second > 0 and first != second
    torch.testing.assert_close(total_aux_loss(td, seq), first + second)


def test_two_moe_actors_with_one_prefix_are_refused_and_prefixes_separate_them():
    a = make_actor("moe", in_keys=["x"], out_keys=["h"], in_features=6, out_features=6)
    b = make_actor("moe", in_keys=["h"], out_keys=["y"], in_features=6, out_features=2)
    with pytest.raises(ConfigError, match="written by two modules"):
        aux_loss_keys(TensorDictSequential(a, b))
    b = make_actor("moe", in_keys=["h"], out_keys=["y"], in_features=6, out_features=2, prefix="moe2")
    seq = TensorDictSequential(a, b)
    assert set(aux_loss_keys(seq)) == {"moe_aux", "moe2_aux"}
    td = seq(TensorDict(x=torch.randn(5, 6), batch_size=[5]))
    assert ("moe2", "gates") in td.keys(True) and ("moe", "gates") in td.keys(True)


def test_make_actor_moe_is_sized_to_the_task_and_hidden_is_honoured():
    small = make_actor("moe", in_features=6, out_features=2, in_keys=["obs"])
    total, _ = count_parameters(small)
    assert total < 50_000  # not the paper's 1.26M for a 6 -> 2 task
    assert small.net.moe.in_features == 32
    wide = make_actor("moe", in_features=6, out_features=2, hidden=(64, 48), post_hidden=40)
    assert wide.net.moe.in_features == 48 and wide.net.post[1].out_features == 40
    paper = make_actor("moe")  # the paper's widths are unchanged
    assert paper.net.moe.in_features == 256 and count_parameters(paper)[0] == 1_564_172
    mlp = make_actor("mlp_small", hidden=(7,))
    assert mlp.module[0].out_features == 7


def test_eval_not_the_exploration_type_turns_the_routing_noise_off():
    # the documented contract: TorchRL runs every loss under DETERMINISTIC, where the
    # training noise must stay, so only .eval() removes it
    module = SparseMoEModule(_randomise(SparseMoE(6, 4, 4, 2)), in_keys=["x"], out_keys=["y"])
    td = TensorDict(x=torch.randn(32, 6), batch_size=[32])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert module.train()(td.clone())["moe", "noise"].abs().sum() > 0
        a, b = module.eval()(td.clone()), module(td.clone())
    torch.testing.assert_close(a["y"], b["y"])
    assert not a["moe", "noise"].any()


def test_module_replays_its_noise():
    module = SparseMoEModule(_randomise(SparseMoE(6, 4, 4, 2)), in_keys=["x"], out_keys=["y"], prefix="m")
    td = module(TensorDict(x=torch.randn(16, 6), batch_size=[16]))
    with replay_recorded_noise(module):
        again = module(td.exclude("y").clone())
    torch.testing.assert_close(again["y"], td["y"])
    with pytest.raises(ValueError, match="no .*'m', 'noise'"), replay_recorded_noise(module):
        module(TensorDict(x=torch.randn(2, 6), batch_size=[2]))


def test_module_argument_errors():
    with pytest.raises(ValueError, match="out_keys must be 1 to 4"):
        SparseMoEModule(SparseMoE(4, 4, 2, 1), in_keys=["x"], out_keys=[])
    with pytest.raises(TypeError, match="SparseMoE"):
        SparseMoEModule(torch.nn.Linear(4, 4), in_keys=["x"], out_keys=["y"])
    with pytest.raises(ValueError, match="prefix"):
        MoEActor(make_actor("moe").net, prefix="")


def test_ensembles_vmap_through_the_dense_reference_as_documented():
    from torch.func import functional_call, stack_module_state

    from parkour_torchrl.modules.moe import dense_moe_reference

    members = [_randomise(SparseMoE(8, 6, 4, 2), seed).eval() for seed in range(3)]
    x = torch.randn(5, 8)
    with pytest.raises(RuntimeError, match="scatter_"):  # the sparse dispatch cannot be vmapped
        torch.vmap(lambda xi: members[0](xi)[0])(torch.randn(5, 4, 8))

    class Dense(torch.nn.Module):
        def __init__(self, moe):
            super().__init__()
            self.moe = moe

        def forward(self, x):
            return dense_moe_reference(self.moe, x)[0]

    params, buffers = stack_module_state(members)
    base = Dense(SparseMoE(8, 6, 4, 2).eval())
    stacked = {f"moe.{k}": v for k, v in {**params, **buffers}.items()}
    out = torch.vmap(lambda p, xi: functional_call(base, p, (xi,)), in_dims=(0, None))(stacked, x)
    torch.testing.assert_close(out, torch.stack([m(x)[0] for m in members]), atol=1e-5, rtol=1e-5)


@pytest.mark.slow
def test_fullgraph_compile_fails_on_the_host_read_block_sizes_as_documented():
    moe = _randomise(SparseMoE(8, 6, 4, 2)).eval()
    with pytest.raises(Exception, match="data-dependent|Data-dependent|graph break|tolist"):
        torch.compile(moe, fullgraph=True)(torch.randn(5, 8))
