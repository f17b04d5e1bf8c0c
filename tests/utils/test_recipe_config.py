"""The recipes' config sections as dataclasses: one source for the defaults, the checks and the YAML built on them."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from parkour_torchrl.configs import env_defaults
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.recipe_config import (
    DAggerConfig,
    PPOConfig,
    StudentNetConfig,
    check_ppo_teacher_config,
    check_student_config,
)

CONF = Path(__file__).resolve().parents[2] / "conf"


def _compose(config_name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name=config_name, overrides=list(overrides)), resolve=False)


def test_the_composed_sections_are_the_dataclasses_defaults():
    assert _compose("ppo_teacher", "algo=paper")["algo"] == PPOConfig.defaults()  # EP's, nothing restated
    student = _compose("student")
    assert student["algo"] == DAggerConfig.defaults() and student["student"] == StudentNetConfig.defaults()
    small = _compose("ppo_teacher")["algo"]
    assert {k for k in small if small[k] != PPOConfig.defaults()[k]} == {
        "max_iterations", "epochs", "adaptive_kl", "lr", "init_action_std"}


def _leaves(node: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in node.items():
        if isinstance(value, dict) and value:
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


@pytest.mark.parametrize("path, base", [
    ("env/small.yaml", env_defaults), ("algo/paper.yaml", PPOConfig.defaults), ("algo/small.yaml", PPOConfig.defaults),
])
def test_the_yaml_lists_only_what_differs_from_the_dataclass(path, base):
    written = yaml.safe_load((CONF / path).read_text())
    written.pop("defaults", None)
    written.pop("name", None)
    defaults = _leaves(base())
    same = {k: v for k, v in _leaves(written).items() if k in defaults and defaults[k] == v}
    assert same == {}, f"conf/{path} restates the defaults of {same}"


def test_the_student_yaml_leaves_its_sections_to_the_dataclasses():
    written = yaml.safe_load((CONF / "student.yaml").read_text())
    assert "algo" not in written and "student" not in written


@pytest.mark.parametrize("section, values, message", [
    (PPOConfig, {"lr": -1}, r"^algo\.lr must be a finite number > 0, got -1$"),
    (PPOConfig, {"adaptive_kl": 1}, r"^algo\.adaptive_kl must be true or false, got 1$"),
    (PPOConfig, {"min_lr": 1e-2, "max_lr": 1e-3}, r"^algo\.min_lr must be <= algo\.max_lr = 0\.001, got 0\.01$"),
    (DAggerConfig, {"loss_function": "huber"}, r"^algo\.loss_function must be one of \('l2', 'l1', 'smooth_l1'\)"),
    (StudentNetConfig, {"hidden_size": 0}, r"^student\.hidden_size must be an integer >= 1, got 0$"),
])
def test_a_section_checks_its_fields_when_it_is_made(section, values, message):
    with pytest.raises(ConfigError, match=message):
        section(**values)
    with pytest.raises(ConfigError, match=message):
        section.from_config(OmegaConf.create(values))


def test_an_unknown_setting_of_a_section_is_named():
    # a typo added from the command line (+algo.lrr=1) was accepted and ignored
    with pytest.raises(ConfigError, match=r"^algo has no setting 'lrr'; expected some of \['action_delay_from_iteration'"):
        check_ppo_teacher_config({"algo": {"lrr": 1.0}})
    with pytest.raises(ConfigError, match=r"^student has no setting 'hiden_size'"):
        check_student_config({"student": {"hiden_size": 64}})


def test_a_resumed_checkpoints_saved_algo_still_builds():
    import torch

    saved = torch.load(Path(__file__).resolve().parents[2] / "pretrained" / "teacher_moe_cpu.pt",
                       map_location="cpu", weights_only=False)["config"]
    assert PPOConfig.from_config(saved["algo"]).max_iterations == saved["algo"]["max_iterations"]


# ------------------------------------------------------------------ issue 27 item 7: every recipe field in a dataclass
def test_the_composed_recipes_are_their_dataclasses_defaults():
    from parkour_torchrl.configs import AnalyzeExpertsConfig, EvaluateConfig, ExportConfig
    from parkour_torchrl.utils.recipe_config import (
        CheckpointConfig,
        DistributedConfig,
        LoggerConfig,
        MoEModelConfig,
        StudentRunConfig,
        TeacherRunConfig,
    )

    teacher = _compose("ppo_teacher", "logger=csv")
    assert {k: teacher[k] for k in TeacherRunConfig.defaults()} == TeacherRunConfig.defaults()
    assert teacher["distributed"] == DistributedConfig.defaults() and teacher["checkpoint"] == CheckpointConfig.defaults()
    assert teacher["logger"] == LoggerConfig.defaults() and teacher["model"] == MoEModelConfig.defaults()
    student = _compose("student")
    assert {k: student[k] for k in StudentRunConfig.defaults()} == StudentRunConfig.defaults()
    for name, cls in (("evaluate", EvaluateConfig), ("export", ExportConfig), ("analyze_experts", AnalyzeExpertsConfig)):
        composed = _compose(name)
        composed.pop("hydra", None)
        assert composed == cls.defaults(), name


@pytest.mark.parametrize("path, fields", [
    ("ppo_teacher.yaml", set()), ("student.yaml", {"env", "checkpoint"}), ("evaluate.yaml", set()),
    ("export.yaml", set()), ("analyze_experts.yaml", set()), ("logger/csv.yaml", set()),
    ("logger/tensorboard.yaml", {"kind"}), ("logger/wandb.yaml", {"kind", "mode", "project"}),
    ("model/moe.yaml", set()), ("model/custom.yaml", set()), ("model/mlp_small.yaml", {"name"}),
])
def test_the_recipe_and_group_yaml_lists_only_what_differs(path, fields):
    written = yaml.safe_load((CONF / path).read_text())
    assert set(written) - {"defaults", "hydra"} == fields


@pytest.mark.parametrize("make, message", [
    (lambda: check_ppo_teacher_config({"seed": -1}), r"^seed must be an integer >= 0, got -1$"),
    (lambda: check_ppo_teacher_config({"update_threads": 0}), r"^update_threads must be an integer >= 1 or null, got 0$"),
    (lambda: check_ppo_teacher_config({"imports": "examples/x.py"}), r"^imports must be a list of modules or Python files"),
    (lambda: check_ppo_teacher_config({"distributed": {"timeout_s": 0}}),
     r"^distributed\.timeout_s must be a finite number > 0, got 0$"),
    (lambda: check_ppo_teacher_config({"checkpoint": {"every": 0}}), r"^checkpoint\.every must be an integer >= 1, got 0$"),
    (lambda: check_ppo_teacher_config({"logger": {"kind": "mlflow"}}), r"^logger\.kind must be one of \('csv', "),
    (lambda: check_ppo_teacher_config({"model": {"name": "moe", "noisy_gating": "yes"}}),
     r"^model\.noisy_gating must be true or false, got 'yes'$"),
    (lambda: check_ppo_teacher_config({"model": {"name": "mlp_small", "top_k": 4}}),
     r"^model has no setting 'top_k'; expected some of \['name'\]$"),
    (lambda: check_ppo_teacher_config({"sede": 1}), r"^no setting 'sede'; expected some of \['device', "),
    (lambda: check_student_config({"depth_mode": "noisy"}), r"^depth_mode must be one of \('train', 'deploy'\)"),
    (lambda: check_student_config({"distributed": {"verify_every": 0}}),
     r"^distributed\.verify_every must be an integer >= 1 or null, got 0$"),
])
def test_the_recipes_fields_are_checked_where_their_dataclass_is_built(make, message):
    with pytest.raises(ConfigError, match=message):
        make()


def test_the_tools_configs_check_their_fields_and_across_them():
    from parkour_torchrl.configs import AnalyzeExpertsConfig, EvaluateConfig, ExportConfig

    with pytest.raises(ConfigError, match=r"^video=true films a box trial: suite must include box, got \['parkour'\]$"):
        EvaluateConfig(checkpoint="x.pt", video=True, suite=["parkour"])
    with pytest.raises(ConfigError, match=r"^tolerance must be a finite number > 0, got 0$"):
        ExportConfig(checkpoint="x.pt", tolerance=0)
    with pytest.raises(ConfigError, match=r"^dead_fraction must be a finite number > 0, got -1$"):
        AnalyzeExpertsConfig.from_config(OmegaConf.create({"checkpoint": "x.pt", "dead_fraction": -1}))


def test_the_help_describes_the_model_and_distributed_fields_from_their_dataclasses():
    from parkour_torchrl.configs import TEACHER_SECTIONS
    from parkour_torchrl.utils.hydra_app import _section_help

    docs, rules = _section_help(TEACHER_SECTIONS)
    assert docs["model.num_experts"] == "experts of the MoE layer."  # moe.yaml had no word on it
    assert "591-wide actor input" in docs["model.network"]  # custom.yaml's comment, now CustomModelConfig's
    assert docs["seed"].startswith("the seed of torch") and docs["distributed.timeout_s"].startswith("how long")
    assert rules["distributed.timeout_s"]("x") == "a finite number > 0"
