"""The depth student: a copy of the teacher's actor on the depth encoder, ROA and the velocity estimate."""

import math

import pytest
import torch
from torchrl.envs.utils import step_mdp
from torchrl.modules import set_recurrent_mode

from parkour_torchrl import layout
from parkour_torchrl.errors import CheckpointError, CheckpointNotFoundError
from parkour_torchrl.modules.student import (
    DEPTH_GRU_STATE_KEY,
    DEPTH_LATENT_KEY,
    STUDENT_ACTOR_INPUT_KEY,
    STUDENT_HEADING_KEY,
    YAW_ESTIMATE_KEY,
    EstimatedHeading,
    StudentModel,
    load_teacher_checkpoint,
)
from parkour_torchrl.modules.teacher import ACTOR_PROPRIO_KEY, PROPRIO_HISTORY_KEY, TeacherModel, example_teacher_observation
from parkour_torchrl.utils import load_checkpoint, make_training_checkpoint, save_checkpoint


def _obs(batch):
    td = example_teacher_observation(batch)
    td["depth"] = torch.rand(batch, 1, *layout.DEPTH_PROCESSED_HW) - 0.5
    td["is_init"] = torch.ones(batch, 1, dtype=torch.bool)
    return td


@pytest.mark.parametrize("name", ["moe", "mlp_small"])
def test_student_copies_the_teachers_networks_and_fills_the_591_layout(name):
    torch.manual_seed(0)
    teacher = TeacherModel(name).eval()  # eval: no MoE routing noise
    student = StudentModel.from_teacher(teacher)
    teacher_actor = teacher.actor.net if name == "moe" else teacher.actor.module
    student_actor = student.actor.net if name == "moe" else student.actor.module
    for (k, a), (_, b) in zip(teacher_actor.state_dict().items(), student_actor.state_dict().items()):
        assert torch.equal(a, b), k
        assert a.data_ptr() != b.data_ptr()  # a copy: DAgger leaves the teacher as it was
    td = student.eval().policy(_obs(5))
    x = td[STUDENT_ACTOR_INPUT_KEY]
    assert x.shape == (5, 591) and td["action"].shape == (5, layout.ACTION_DIM)
    part = {n: layout.actor_input_slice(n) for n, _ in layout.ACTOR_INPUT_LAYOUT}
    assert torch.equal(x[:, part["proprio"]], td[ACTOR_PROPRIO_KEY])
    assert torch.equal(x[:, part["perception_latent"]], td[DEPTH_LATENT_KEY])
    assert torch.equal(x[:, part["proprio_history"]], td[PROPRIO_HISTORY_KEY])
    with torch.no_grad():
        phys = teacher.history_encoder.module(td[PROPRIO_HISTORY_KEY])
        velocity = teacher.velocity_estimator.module(td[ACTOR_PROPRIO_KEY])
    assert torch.allclose(x[:, part["phys_latent"]], phys)
    assert torch.allclose(x[:, part["robot_latent"]][:, :3], velocity)
    assert (x[:, part["robot_latent"]][:, 3:] == 0).all()
    with torch.no_grad():
        same_input = teacher_actor(x)
    same_input = same_input[0] if name == "moe" else same_input
    assert torch.allclose(td["action"], same_input)  # the teacher's actor, as it was, on the student's input


def test_heading_uses_the_estimate_only_where_delta_yaw_is_small():
    oracle = torch.tensor([[0.59, 1.0], [-0.59, -1.0], [0.61, 0.0], [-0.61, 0.0]])
    estimate = torch.full((4, 2), 0.25, requires_grad=True)
    heading, ok = EstimatedHeading()(oracle, estimate)
    assert ok.squeeze(-1).tolist() == [True, True, False, False]
    assert torch.equal(heading[:2], estimate[:2].detach()) and torch.equal(heading[2:], oracle[2:])
    assert not heading.requires_grad  # the estimate enters the actor detached (EP)
    heading, ok = EstimatedHeading(math.inf)(oracle, estimate)
    assert ok.all() and torch.equal(heading, estimate.detach())
    with pytest.raises(ValueError, match="threshold"):
        EstimatedHeading(0.0)


def test_deploy_always_uses_the_estimate():
    student = StudentModel(TeacherModel("mlp_small")).deploy()
    td = _obs(3)
    td["heading"] = torch.full((3, 2), 2.0)
    td = student.policy(td)
    assert torch.equal(td[STUDENT_HEADING_KEY], td[YAW_ESTIMATE_KEY]) and not student.training


def test_trainable_parameters_are_the_depth_encoder_history_encoder_and_actor():
    student = StudentModel(TeacherModel("moe"))
    trainable = {id(p) for p in student.trainable_parameters()}
    for module in (student.depth_encoder, student.history_encoder, student.actor):
        assert all(id(p) in trainable for p in module.parameters())
    assert not any(id(p) in trainable for p in student.velocity_estimator.parameters())


def test_sequence_replay_equals_the_step_by_step_rollout_across_episode_starts():
    """The GRU in recurrent mode over (envs, time), restarting at is_init, equals stepping it one step at a time."""
    torch.manual_seed(0)
    student = StudentModel(TeacherModel("mlp_small"), hidden_size=16).eval()
    envs, steps = 3, 6
    is_init = torch.zeros(envs, steps, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 3] = is_init[2, 4] = True
    td = _obs(envs)
    td[DEPTH_GRU_STATE_KEY] = torch.zeros(envs, 1, 16)
    frames = []
    with torch.no_grad():
        for t in range(steps):
            obs = _obs(envs)
            obs["is_init"] = is_init[:, t]
            obs[DEPTH_GRU_STATE_KEY] = torch.where(is_init[:, t, :, None], 0.0, td[DEPTH_GRU_STATE_KEY])
            out = student.policy(obs)
            frames.append(out.clone())
            td = step_mdp(out, keep_other=False, exclude_action=False)
        stepped = torch.stack(frames, dim=1)
        with set_recurrent_mode(True):
            replayed = student.policy(stepped.exclude("action", "next", DEPTH_LATENT_KEY).clone())
    assert torch.allclose(replayed["action"], stepped["action"], atol=1e-6)
    assert torch.allclose(replayed[YAW_ESTIMATE_KEY], stepped[YAW_ESTIMATE_KEY], atol=1e-6)


def test_config_rebuilds_and_checkpoint_round_trip(tmp_path):
    student = StudentModel(TeacherModel("moe", top_k=2), hidden_size=32, yaw_threshold=0.5)
    path = save_checkpoint(make_training_checkpoint(iteration=3, model=student, optimizers={}), tmp_path / "s.pt")
    loaded = StudentModel.from_checkpoint(path)
    assert loaded.config == student.config and loaded.config["actor_kwargs"] == {"top_k": 2}
    for (k, a), (_, b) in zip(student.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k


def test_from_teacher_checkpoint_and_its_errors(tmp_path):
    teacher = TeacherModel("mlp_small")
    path = save_checkpoint(make_training_checkpoint(iteration=0, model=teacher, optimizers={}), tmp_path / "t.pt")
    student = StudentModel.from_teacher(path)
    assert student.config["teacher_config"] == teacher.config
    assert torch.equal(student.actor.module[0].weight, teacher.actor.module[0].weight)

    with pytest.raises(CheckpointNotFoundError, match="no teacher checkpoint at .*missing.pt"):
        StudentModel.from_teacher(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="corrupt.pt cannot be read"):
        StudentModel.from_teacher(corrupt)
    other = save_checkpoint({"iteration": 0, "weights": torch.ones(1)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="other.pt is not a teacher checkpoint"):
        load_teacher_checkpoint(other)
    student_path = save_checkpoint(make_training_checkpoint(iteration=0, model=student, optimizers={}),
                                   tmp_path / "student.pt")
    with pytest.raises(CheckpointError, match="student.pt is a student checkpoint, not a teacher"):
        StudentModel.from_teacher(student_path)
    assert load_checkpoint(path)["iteration"] == 0


def test_on_the_camera_env_the_collector_carries_the_gru_state_and_a_replay_gives_the_collected_actions():
    """Through TorchRL's tools only (InitTracker, the primer, the collector): the state carried from one batch to
    the next, zeroed at resets, and the recurrent-mode replay of a batch equal to its step-by-step collection."""
    from torchrl.collectors import Collector
    from torchrl.envs import TransformedEnv

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.modules.student import student_env_transforms

    torch.manual_seed(0)
    student = StudentModel(TeacherModel("mlp_small"), hidden_size=16)
    env = TransformedEnv(ParkourEnv(num_envs=3, terrain={"num_rows": 2, "num_cols": 6}, seed=0, depth_camera=True,
                                    episode_length_s=0.2),  # 10 steps: a reset inside the second batch
                         student_env_transforms(student))
    collector = Collector(env, student.policy, frames_per_batch=3 * 8, total_frames=3 * 16,
                          auto_register_policy_transforms=False)
    first, second = [batch.clone() for batch in collector]
    collector.shutdown()
    env.close()
    assert first["depth"].shape == (3, 8, 1, *layout.DEPTH_PROCESSED_HW)
    assert torch.equal(second[DEPTH_GRU_STATE_KEY][:, 0], first["next", DEPTH_GRU_STATE_KEY][:, -1])
    starts = second["is_init"].squeeze(-1)
    assert starts[:, 2].all() and not starts[:, :2].any()  # step 10 of each episode-of-10 is a fresh start
    assert (second[DEPTH_GRU_STATE_KEY][starts] == 0).all()
    with torch.no_grad(), set_recurrent_mode(True):
        replayed = student.policy(second.exclude("action", "next").clone())
    assert torch.allclose(replayed["action"], second["action"], atol=1e-5)


# ------------------------------------------------------------------ issue 23: the CNN encodes each new frame once
def _held_frame_segment(student, envs, steps, new_at, held_same_image):
    """Steps ``student.policy`` one step at a time over frames new at ``new_at`` (env -> steps), else held."""
    from parkour_torchrl.modules.student import DEPTH_CODE_KEY, DEPTH_FRESH_KEY

    td = _obs(envs)
    td[DEPTH_GRU_STATE_KEY] = torch.zeros(envs, 1, 16)
    td[DEPTH_CODE_KEY] = torch.zeros(envs, layout.PERCEPTION_LATENT_DIM)
    image = torch.rand(envs, 1, *layout.DEPTH_PROCESSED_HW) - 0.5
    frames = []
    for t in range(steps):
        obs = _obs(envs)
        fresh = torch.tensor([[t in new_at[e]] for e in range(envs)])
        image = torch.where(fresh[:, :, None, None], torch.rand_like(image) - 0.5, image)
        # a held frame's image: the same capture, or (train-mode noise) redrawn every step
        obs["depth"] = image.clone() if held_same_image else torch.where(
            fresh[:, :, None, None], image, torch.rand_like(image) - 0.5)
        obs["is_init"] = torch.zeros(envs, 1, dtype=torch.bool) if t else torch.ones(envs, 1, dtype=torch.bool)
        obs[DEPTH_FRESH_KEY] = fresh
        obs[DEPTH_GRU_STATE_KEY], obs[DEPTH_CODE_KEY] = td[DEPTH_GRU_STATE_KEY], td[DEPTH_CODE_KEY]
        out = student.policy(obs)
        frames.append(out.clone())
        td = step_mdp(out, keep_other=False, exclude_action=False)
    return torch.stack(frames, dim=1)


def test_the_cnn_encodes_each_new_frame_once_and_a_segment_replay_holds_the_same_codes():
    """Collection and the recurrent replay run the CNN on the new frames only; both hold the same codes, which
    equal the CNN on every step where a held frame is the same image."""
    from parkour_torchrl.modules.encoders import DepthEncoder, HeldFrameBackbone

    torch.manual_seed(0)
    student = StudentModel(TeacherModel("mlp_small"), hidden_size=16).eval()
    backbone = student.depth_encoder[0]
    assert isinstance(backbone, HeldFrameBackbone)
    images = []
    backbone.module.image.register_forward_pre_hook(lambda module, args: images.append(args[0].shape[0]))
    new_at = {0: {0, 5}, 1: {0, 3, 8}}
    with torch.no_grad():
        stepped = _held_frame_segment(student, 2, 10, new_at, held_same_image=False)
        assert sum(images) == 5  # not 20
        images.clear()
        with set_recurrent_mode(True):
            replayed = student.policy(stepped.exclude("action", "next", DEPTH_LATENT_KEY).clone())
        assert sum(images) == 5
        assert torch.allclose(replayed["action"], stepped["action"], atol=1e-6)
        assert torch.allclose(replayed[YAW_ESTIMATE_KEY], stepped[YAW_ESTIMATE_KEY], atol=1e-6)
        same = _held_frame_segment(student, 2, 10, new_at, held_same_image=True)
        every_step = DepthEncoder(proprio_key=ACTOR_PROPRIO_KEY, latent_key=DEPTH_LATENT_KEY, yaw_key=YAW_ESTIMATE_KEY,
                                  recurrent_state_key=DEPTH_GRU_STATE_KEY, hidden_size=16)
        every_step.load_state_dict(student.depth_encoder.state_dict())
        with set_recurrent_mode(True):
            plain = every_step(same.select("depth", ACTOR_PROPRIO_KEY, "is_init", DEPTH_GRU_STATE_KEY).clone())
    assert torch.allclose(plain[YAW_ESTIMATE_KEY], same[YAW_ESTIMATE_KEY], atol=1e-6)
    assert torch.allclose(plain[DEPTH_LATENT_KEY], same[DEPTH_LATENT_KEY], atol=1e-6)


def test_a_segment_replay_trains_each_new_frames_cnn_pass_through_every_step_that_holds_it():
    from parkour_torchrl.modules.student import DEPTH_CODE_KEY

    torch.manual_seed(0)
    student = StudentModel(TeacherModel("mlp_small"), hidden_size=16)
    with torch.no_grad():
        stepped = _held_frame_segment(student, 2, 6, {0: {0, 4}, 1: {0}}, held_same_image=False)
    segment = stepped.exclude("action", "next", DEPTH_LATENT_KEY).clone()
    segment[DEPTH_CODE_KEY] = segment[DEPTH_CODE_KEY].requires_grad_(True)
    with set_recurrent_mode(True):
        out = student.policy(segment)
    out[YAW_ESTIMATE_KEY][:, 1:4].sum().backward()  # steps that hold frame 0's code only
    grad = student.depth_encoder[0].module.image[0].weight.grad
    assert grad is not None and grad.abs().sum() > 0
    assert segment[DEPTH_CODE_KEY].grad is None or segment[DEPTH_CODE_KEY].grad.abs().sum() == 0  # detached start
