"""Config checks before anything is built, and the config a resumed run uses."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils import (
    check_ppo_teacher_config,
    config_for_resume,
    register_resolvers,
    resolve_device,
)
from parkour_torchrl.utils.config import (
    boolean,
    finite_number,
    non_negative_number,
    optional,
    positive_int,
    positive_number,
    require,
    run_dir_of_checkpoint,
    unit_interval,
)


@pytest.mark.parametrize("value", [0, -3, 1.5, "4", True])
def test_the_env_count_is_checked_with_the_teachers_sections(value):
    with pytest.raises(ConfigError, match=r"^env\.num_envs must be an integer >= 1, got"):
        check_ppo_teacher_config({"env": {"num_envs": value}})


@pytest.mark.parametrize("rule, good, bad", [
    (positive_number, 0.5, [0, -1.0, float("inf"), True, "1"]),
    (non_negative_number, 0, [-1e-9, float("nan"), False]),
    (finite_number, -0.25, [float("-inf"), None, True]),
    (optional(positive_int), None, [0, 1.0, True]),
])
def test_require_returns_good_values_and_names_the_setting_of_bad_ones(rule, good, bad):
    assert require("x", good, rule) == good
    for value in bad:
        with pytest.raises(ConfigError, match=rf"^x must be {rule(value)}, got "):
            require("x", value, rule)


def test_absent_sections_are_skipped_and_an_mlp_model_has_no_moe_fields():
    built = check_ppo_teacher_config({"model": {"name": "mlp_small"}})
    assert set(built) == {"", "model"} and built["model"].name == "mlp_small"


@pytest.mark.parametrize("field, value, allowed", [
    ("algo.gamma", 2.0, r"a number in \(0, 1\]"),
    ("algo.gamma", 0.0, r"a number in \(0, 1\]"),
    ("algo.lmbda", float("nan"), r"a number in \(0, 1\]"),
    ("algo.clip_epsilon", -0.2, r"a number in \(0, 1\)"),
    ("algo.lr", 0, "a finite number > 0"),
    ("algo.entropy_coeff", -0.01, "a finite number >= 0"),
    ("algo.adaptive_kl", "yes", "true or false"),
    ("noise", "maybe", "true or false"),
    ("noise", 1, "true or false"),
    ("algo.epochs", 2.5, "an integer >= 1"),
    ("torch_threads", 0, "an integer >= 1 or null"),
    ("logger.kind", "mlflow", "one of"),
    ("seed", -1, "an integer >= 0"),
])
def test_teacher_schema_rejects_values_out_of_range(field, value, allowed):
    cfg = OmegaConf.create({"env": {"num_envs": 4}, "algo": {"steps_per_env": 8, "num_minibatches": 4}})
    OmegaConf.update(cfg, field, value, force_add=True)
    with pytest.raises(ConfigError, match=rf"^{field.replace('.', r'[.]')} must be {allowed}"):
        check_ppo_teacher_config(cfg)


@pytest.mark.parametrize("cfg, match", [
    ({"env": {"num_envs": 4}, "algo": {"steps_per_env": 8, "num_minibatches": 1000}}, "must divide .* = 32, got 1000"),
    ({"algo": {"min_lr": 1e-2, "max_lr": 1e-3}}, r"algo\.min_lr must be <= algo\.max_lr"),
    ({"model": {"name": "moe", "num_experts": 4, "top_k": 5}}, r"model\.top_k must be <= model\.num_experts = 4"),
])
def test_teacher_cross_field_checks(cfg, match):
    with pytest.raises(ConfigError, match=match):
        check_ppo_teacher_config(cfg)


def test_rules_tell_bools_from_numbers():
    assert unit_interval(True) is not None and positive_int(True) is not None
    assert boolean(False) is None and boolean(0) is not None


@pytest.mark.parametrize("value", ["gpu", "cuda:x", 3.5])
def test_resolve_device_names_bad_values(value):
    with pytest.raises(ConfigError, match=r"^device must be 'cpu', 'cuda' or 'cuda:<index>', got"):
        resolve_device(value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without CUDA")
def test_resolve_device_says_cuda_is_missing():
    with pytest.raises(ConfigError, match=r"^device='cuda' but CUDA is not available on this machine"):
        resolve_device("cuda")


def test_config_for_resume_takes_the_checkpoint_and_then_the_command_line():
    composed = OmegaConf.create({
        "seed": 0, "resume": "run/checkpoints/last.pt", "new_field": "default",
        "algo": {"lr": 2e-4, "max_iterations": 300, "epochs": 5},
        "model": {"name": "moe", "num_experts": 16, "top_k": 4},
        "env": {"name": "small", "num_envs": 128},
    })
    saved = {"seed": 3, "resume": None, "algo": {"lr": 1e-3, "max_iterations": 100, "epochs": 2},
             "model": {"name": "mlp_small"}, "env": {"name": "small", "num_envs": 16}}
    cfg = config_for_resume(composed, saved, ["resume=run/checkpoints/last.pt", "algo.max_iterations=300"],
                            groups=["model", "env"])
    assert cfg.seed == 3 and cfg.algo.lr == 1e-3 and cfg.algo.epochs == 2 and cfg.env.num_envs == 16
    assert cfg.algo.max_iterations == 300 and cfg.resume == "run/checkpoints/last.pt"
    assert OmegaConf.to_container(cfg.model) == {"name": "mlp_small"}  # the saved group whole, no MoE fields
    assert cfg.new_field == "default"  # a field the checkpoint predates keeps its default
    group = config_for_resume(composed, saved, ["env=paper", "~new_field"], groups=["model", "env"])
    assert group.env.num_envs == 128 and "new_field" not in group


def test_resolvers_put_a_resumed_run_in_its_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a new run's folder is made where it is resolved
    register_resolvers()
    cfg = OmegaConf.create({"resume": None, "dir": "${resume_run_dir:${resume},outputs/new}",
                            "sub": "${resume_output_subdir:${resume},t0}"})
    assert (cfg.dir, cfg.sub) == ("outputs/new", ".hydra")
    cfg.resume = "outputs/old/checkpoints/iter_000050.pt"
    assert (cfg.dir, cfg.sub) == ("outputs/old", ".hydra/resume_t0")
    assert run_dir_of_checkpoint("elsewhere/teacher.pt") is None


def test_field_docs_keep_a_base_classs_descriptions_and_take_a_subclasss_rewording():
    import dataclasses

    from parkour_torchrl.utils.config import Section, field_docs
    from parkour_torchrl.utils.recipe_config import RunConfig, StudentRunConfig, TeacherRunConfig

    @dataclasses.dataclass(frozen=True)
    class Base(Section):
        """Base.

        Args:
            seed: the seed.
            device: where it runs.
        """

        seed: int = 0
        device: str = "cpu"

    @dataclasses.dataclass(frozen=True)
    class Derived(Base):
        """Derived.

        Args:
            device: where the student runs.
            extra: its own field.
        """

        extra: int = 1

    assert field_docs(Derived) == {"seed": "the seed.", "device": "where the student runs.", "extra": "its own field."}
    assert field_docs(Base) == {"seed": "the seed.", "device": "where it runs."}
    # every field of both recipes' top level is described, once, in the words that fit it
    for cls in (TeacherRunConfig, StudentRunConfig):
        fields = {f.name for f in dataclasses.fields(cls)}
        assert fields <= set(field_docs(cls)), fields - set(field_docs(cls))
    assert field_docs(StudentRunConfig)["resume"].startswith("a student checkpoint")
    assert field_docs(TeacherRunConfig)["resume"] == field_docs(RunConfig)["resume"]
