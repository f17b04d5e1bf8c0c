
import pytest
import torch

from parkour_torchrl import layout
from parkour_torchrl.modules import count_parameters
from parkour_torchrl.modules.teacher import (
    ACTOR_INPUT_KEY,
    ACTOR_PROPRIO_KEY,
    CRITIC_INPUT_DIM,
    PROPRIO_HISTORY_KEY,
    TeacherModel,
    example_teacher_observation,
    make_teacher_policy,
)


def _slices():
    out, start = {}, 0
    for name, width in layout.ACTOR_INPUT_LAYOUT:
        out[name] = slice(start, start + width)
        start += width
    return out


def test_actor_input_is_the_591_layout_in_order():
    torch.manual_seed(0)
    model = TeacherModel("mlp_small")
    td = model.policy(example_teacher_observation(5))
    x = td[ACTOR_INPUT_KEY]
    assert x.shape == (5, layout.ACTOR_INPUT_DIM) == (5, 591)
    s = _slices()
    assert torch.equal(x[:, s["proprio"]], td[ACTOR_PROPRIO_KEY])
    assert torch.equal(x[:, s["heading"]], td["heading"])
    assert torch.equal(x[:, s["perception_latent"]], td["perception_latent"])
    assert torch.equal(x[:, s["phys_latent"]], td["phys_latent"])
    assert torch.equal(x[:, s["robot_latent"]], td["priv_robot"])
    assert torch.equal(x[:, s["proprio_history"]], td[PROPRIO_HISTORY_KEY])
    assert td["action"].shape == (5, 12) and td["action_log_prob"].shape == (5,)


def test_initial_action_std_and_bad_value():
    policy = make_teacher_policy("mlp_small", init_action_std=0.5)
    td = policy(example_teacher_observation(3))
    torch.testing.assert_close(td["scale"], torch.full((3, 12), 0.5))
    with pytest.raises(ValueError, match="init_action_std"):
        make_teacher_policy("mlp_small", init_action_std=0.0)


def test_critic_reads_only_noise_free_observations():
    torch.manual_seed(0)
    model = TeacherModel("mlp_small")
    td = example_teacher_observation(4)
    v = model.critic(td.clone())["state_value"]
    noisy = td.clone()
    noisy[ACTOR_PROPRIO_KEY] += 1.0
    noisy[PROPRIO_HISTORY_KEY] += 1.0
    assert torch.equal(model.critic(noisy)["state_value"], v)
    clean_changed = td.clone()
    clean_changed["critic", "proprio"] += 1.0
    assert not torch.equal(model.critic(clean_changed)["state_value"], v)
    assert CRITIC_INPUT_DIM == 48 + 2 + 132 + 29 + 9


@pytest.mark.parametrize("name", ["moe", "mlp_large"])
def test_from_config_rebuilds_the_same_networks(name):
    model = TeacherModel(name, init_action_std=0.8)
    clone = TeacherModel.from_config(model.config)
    clone.load_state_dict(model.state_dict())
    assert clone.config == model.config
    assert count_parameters(clone.actor) == count_parameters(model.actor)


def test_moe_kwargs_reach_the_actor():
    model = TeacherModel("moe", num_experts=8, top_k=2)
    td = model.policy(example_teacher_observation(6))
    assert td["moe", "gates"].shape == (6, 8)
    assert ((td["moe", "gates"] > 0).sum(-1) == 2).all()
    with pytest.raises(ValueError, match="top_k"):
        TeacherModel("moe", top_k=0)
    with pytest.raises(ValueError, match="actor_name"):
        TeacherModel.from_config({"actor_kwargs": {}})


def test_from_checkpoint_restores_weights(tmp_path):
    from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint

    model = TeacherModel("moe", top_k=2)
    path = save_checkpoint(make_training_checkpoint(iteration=3, model=model, optimizers={}), tmp_path / "last.pt")
    clone = TeacherModel.from_checkpoint(path)
    assert clone.config == model.config
    for a, b in zip(model.state_dict().values(), clone.state_dict().values()):
        assert torch.equal(a, b)


def test_the_teacher_module_re_exports_what_the_teacher_sees():
    # recipes, examples and users import the keys and transforms from modules.teacher
    from parkour_torchrl.modules import teacher, teacher_inputs

    assert set(teacher_inputs.__all__) <= set(teacher.__all__)
    for name in teacher_inputs.__all__:
        assert getattr(teacher, name) is getattr(teacher_inputs, name), name
