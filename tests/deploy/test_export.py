import json

import pytest
import torch

from parkour_torchrl.deploy import (
    StudentDeployPolicy,
    TeacherDeployPolicy,
    export_policy,
    load_artifact,
    round_trip_error,
)
from parkour_torchrl.deploy.export import METADATA_FILE
from parkour_torchrl.deploy.mujoco_trial import DepthRenderer, Sim2SimConfig, deploy_scene, run_trial
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.teacher import TeacherModel
from parkour_torchrl.terrain import make_box_course

TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def student_policy(moe_student):
    return StudentDeployPolicy(moe_student).eval()


@pytest.fixture(scope="module")
def recorded(student_policy):
    """The policy's inputs over 15 steps of a plain-MuJoCo box trial (the deployment pipeline's own inputs)."""
    course = make_box_course(0.32)
    model = deploy_scene(course)
    renderer = DepthRenderer(model)
    try:
        with torch.no_grad():
            record = run_trial(student_policy, model, course, renderer, Sim2SimConfig(trials=1, seconds=0.3), seed=0,
                               record_steps=15)
    finally:
        renderer.close()
    assert len(record.recorded_inputs) == 15
    # a carried GRU state and changing frames: not a trivially constant input
    assert float(record.recorded_inputs[-1][3].abs().max()) > 0
    return record.recorded_inputs


def _unused_experts(moe, inputs):
    with torch.no_grad():
        chosen = set()
        for x in inputs:
            chosen |= set(moe.route(x)[1].unique().tolist())
    return sorted(set(range(moe.num_experts)) - chosen)


def test_torchscript_student_round_trip_within_tolerance_on_recorded_inputs(student_policy, recorded, tmp_path):
    artifact = load_artifact(export_policy(student_policy, "torchscript", tmp_path / "student.pt"))
    assert artifact.kind == "student" and artifact.format == "torchscript"
    assert artifact.input_names == ("proprio", "proprio_history", "depth", "depth_gru_state")
    assert artifact.output_names == ("joint_target", "action", "yaw", "next_depth_gru_state")
    assert round_trip_error(student_policy, artifact, recorded) <= TOLERANCE
    # batch sizes other than the trace's
    batch = tuple(torch.cat([r[k] for r in recorded[:5]]) for k in range(4))
    assert round_trip_error(student_policy, artifact, [batch]) <= TOLERANCE


def test_the_artifact_runs_with_torch_alone_and_carries_its_metadata(student_policy, tmp_path):
    path = export_policy(student_policy, "torchscript", tmp_path / "student.pt", {"format_version": 1, "kind": "student",
                         "inputs": [{"name": n, "shape": [-1]} for n in student_policy.input_names],
                         "outputs": [{"name": n, "shape": [-1]} for n in student_policy.output_names], "note": "x"})
    extra = {METADATA_FILE: ""}
    module = torch.jit.load(str(path), _extra_files=extra)  # no parkour_torchrl code involved
    assert json.loads(extra[METADATA_FILE])["note"] == "x"
    outputs = module(*student_policy.example_inputs(1))
    assert [tuple(t.shape) for t in outputs] == [(1, 12), (1, 12), (1, 2), (1, 1, 512)]


def test_the_exported_moe_keeps_its_conditional_compute(moe_teacher, tmp_path):
    # Experts that none of the inputs selects are set to NaN before the export: a dense
    # evaluation masked by the gates would give NaN (NaN * 0), the top-k one does not.
    policy = TeacherDeployPolicy(moe_teacher).eval()
    inputs = [policy.example_inputs(1), policy.example_inputs(3)]
    moe = moe_teacher.actor.net.moe
    with torch.no_grad():
        expected = [policy(*x) for x in inputs]
        hidden = [policy.actor.net.pre(_teacher_actor_input(policy, x)) for x in inputs]
    unused = _unused_experts(moe, hidden)
    assert unused, "the inputs select every expert"
    saved = moe.weight.data.clone()
    try:
        moe.weight.data[unused] = float("nan")
        artifact = load_artifact(export_policy(policy, "torchscript", tmp_path / "teacher.pt"))
    finally:
        moe.weight.data.copy_(saved)
    for x, reference in zip(inputs, expected):
        outputs = artifact(*x)
        assert all(bool(torch.isfinite(o).all()) for o in outputs)
        assert max(float((o - r).abs().max()) for o, r in zip(outputs, reference)) <= TOLERANCE


def _teacher_actor_input(policy, inputs):
    # the actor input the teacher's deploy module builds, for the routing check above
    proprio, history, heading, scandots, priv_phys, priv_robot = inputs
    return torch.cat((proprio, heading, policy.scandots_encoder(scandots), policy.physics_encoder(priv_phys),
                      priv_robot, history), dim=-1)


def test_torch_export_teacher_round_trip_within_tolerance(tmp_path):
    policy = TeacherDeployPolicy(TeacherModel("mlp_small").eval()).eval()
    artifact = load_artifact(export_policy(policy, "torch_export", tmp_path / "teacher.pt2"))
    assert artifact.kind == "teacher"
    assert [e["name"] for e in artifact.metadata["inputs"] if e["privileged"]] == ["heading", "scandots", "priv_phys",
                                                                                   "priv_robot"]
    torch.manual_seed(0)
    inputs = [policy.example_inputs(1), tuple(3 * torch.randn_like(t) for t in policy.example_inputs(7))]
    assert round_trip_error(policy, artifact, inputs) <= TOLERANCE


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["torch_export", "onnx"])
def test_moe_student_and_teacher_round_trip_in_the_other_formats(student_policy, moe_teacher, recorded, fmt, tmp_path):
    if fmt == "onnx":
        pytest.importorskip("onnxscript")
        pytest.importorskip("onnxruntime")
    suffix = {"torch_export": ".pt2", "onnx": ".onnx"}[fmt]
    artifact = load_artifact(export_policy(student_policy, fmt, tmp_path / f"student{suffix}"))
    assert round_trip_error(student_policy, artifact, recorded) <= TOLERANCE
    teacher = TeacherDeployPolicy(moe_teacher).eval()
    artifact = load_artifact(export_policy(teacher, fmt, tmp_path / f"teacher{suffix}"))
    assert round_trip_error(teacher, artifact, [teacher.example_inputs(1), teacher.example_inputs(5)]) <= TOLERANCE


def test_bad_paths_and_formats_are_one_line_errors(student_policy, tmp_path):
    with pytest.raises(ConfigError, match="format must be one of"):
        export_policy(student_policy, "tflite", tmp_path / "x.tflite")
    with pytest.raises(ConfigError, match="no such file"):
        load_artifact(tmp_path / "missing.pt")
    (tmp_path / "x.bin").write_bytes(b"123")
    with pytest.raises(ConfigError, match="suffix must be one of"):
        load_artifact(tmp_path / "x.bin")
    (tmp_path / "junk.pt").write_bytes(b"not an archive")
    with pytest.raises(ConfigError, match="cannot be read as a torchscript artifact"):
        load_artifact(tmp_path / "junk.pt")


# --- issue 24: one line for a file that is no artifact -------------------------------


def test_a_truncated_artifact_or_a_training_checkpoint_is_one_line(tmp_path):
    from parkour_torchrl.deploy import TeacherDeployPolicy
    from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint

    policy = TeacherDeployPolicy(TeacherModel("mlp_small").eval())
    artifact = export_policy(policy, "torch_export", tmp_path / "teacher.pt2")
    data = artifact.read_bytes()
    truncated = tmp_path / "truncated.pt2"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match=r"truncated\.pt2 cannot be read as a torch_export artifact .*truncated"):
        load_artifact(truncated)
    net = torch.nn.Linear(2, 2)
    net.config = {"actor_name": "mlp_small", "actor_kwargs": {}}
    ckpt = save_checkpoint(make_training_checkpoint(iteration=0, model=net, optimizers={}), tmp_path / "last.pt")
    with pytest.raises(ConfigError, match=r"is a training checkpoint .*export it first with `python recipes/export\.py"):
        load_artifact(ckpt)
    assert load_artifact(export_policy(policy, "torchscript", tmp_path / "teacher.pt")).kind == "teacher"
