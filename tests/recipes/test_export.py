"""recipes/export.py on a small student checkpoint (an untrained MoE student and its teacher)."""

import json
import subprocess
import sys

import pytest
import torch

from parkour_torchrl.deploy import load_artifact
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.student import StudentModel
from parkour_torchrl.modules.teacher import TeacherModel
from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint
from tests.recipes.recipe_helpers import ROOT, compose_config, load_recipe

export_recipe = load_recipe("export")


@pytest.fixture(scope="module")
def student_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    teacher = TeacherModel("moe")
    student = StudentModel.from_teacher(teacher)
    payload = make_training_checkpoint(iteration=4, model=student, optimizers={},
                                       extra={"teacher_config": teacher.config, "teacher_model": teacher.state_dict()})
    return save_checkpoint(payload, tmp_path_factory.mktemp("student") / "last.pt")


def test_exports_the_student_and_checks_its_round_trip_on_recorded_steps(student_checkpoint, tmp_path, capsys):
    cfg = compose_config("export", f"checkpoint={student_checkpoint}", "formats=[torchscript]", "check_steps=5")
    report = export_recipe.export(cfg, tmp_path)
    assert json.loads((tmp_path / "export.json").read_text()) == json.loads(json.dumps(report))
    assert report["kind"] == "student" and report["actor"] == "moe" and report["iteration"] == 4
    assert report["recorded_steps"] == 5
    (row,) = report["artifacts"]
    assert row["status"] == "ok" and row["max_abs_error"] <= 1e-5 and row["size_bytes"] > 1e6
    artifact = load_artifact(row["path"])
    assert artifact.metadata["checkpoint"] == str(student_checkpoint.resolve()) and artifact.kind == "student"
    assert "| torchscript | ok |" in capsys.readouterr().out


def test_the_teacher_a_student_checkpoint_stores_exports_with_its_privileged_inputs(student_checkpoint, tmp_path):
    cfg = compose_config("export", f"checkpoint={student_checkpoint}", "policy=teacher", "formats=[torchscript]",
                         "check_steps=3")
    (row,) = export_recipe.export(cfg, tmp_path)["artifacts"]
    assert row["status"] == "ok" and row["max_abs_error"] <= 1e-5
    inputs = load_artifact(row["path"]).metadata["inputs"]
    assert [i["name"] for i in inputs if i["privileged"]] == ["heading", "scandots", "priv_phys", "priv_robot"]


def test_settings_are_checked_before_the_checkpoint_is_read(tmp_path):
    with pytest.raises(ConfigError, match="^checkpoint must be a checkpoint path"):
        export_recipe.export(compose_config("export"), tmp_path)
    missing = "checkpoint=/nonexistent/last.pt"
    with pytest.raises(ConfigError, match=r"^formats must be a non-empty list of \('torchscript', 'torch_export', "
                                          r"'onnx'\), got \['tflite'\]"):
        export_recipe.export(compose_config("export", missing, "formats=[tflite]"), tmp_path)
    with pytest.raises(ConfigError, match="^policy must be one of"):
        export_recipe.export(compose_config("export", missing, "policy=critic"), tmp_path)
    with pytest.raises(ConfigError, match="^checkpoint=/nonexistent/last.pt: no such file"):
        export_recipe.export(compose_config("export", missing), tmp_path)


def test_an_unknown_option_on_the_command_line_is_a_one_line_error(tmp_path):
    # (a missing checkpoint is the ConfigError above, which the recipe's main prints the same way)
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "export.py"), "checkpoint=/nonexistent/last.pt",
                           "formts=[onnx]", f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    message = "export: error: unknown option 'formts'; allowed: checkpoint, policy, formats, check_steps, "
    assert proc.stderr.strip().startswith(message) and len(proc.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ issue 24: a NaN policy or a skipped format is no success
def test_a_policy_that_outputs_nan_fails_its_round_trip():
    from parkour_torchrl.deploy import TeacherDeployPolicy, round_trip_error

    policy = TeacherDeployPolicy(TeacherModel("mlp_small").eval())

    def all_nan(*inputs):
        return [torch.full_like(out, float("nan")) for out in policy(*inputs)]

    assert torch.isnan(torch.tensor(round_trip_error(policy, all_nan, [policy.example_inputs(2)])))


def test_a_format_that_could_not_export_fails_the_run(student_checkpoint, tmp_path, monkeypatch):
    def no_onnx(*args, **kwargs):
        raise ImportError("No module named 'onnx'")

    monkeypatch.setattr(export_recipe, "export_policy", no_onnx)
    monkeypatch.setattr(export_recipe, "record_inputs", lambda policy, steps, seed: [policy.example_inputs(1)] * steps)
    cfg = compose_config("export", f"checkpoint={student_checkpoint}", "formats=[onnx]", "check_steps=2")
    report = export_recipe.export(cfg, tmp_path)
    assert report["artifacts"][0]["status"] == "skipped"
    assert export_recipe.exit_status(report) == 1
