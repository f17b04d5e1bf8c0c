"""The recipes as Hydra apps: a sweep's bad point fails its own job, and --help describes the fields."""

import pytest
from hydra import compose, initialize_config_dir

from parkour_torchrl.configs import RECIPE_SECTIONS, register_configs
from parkour_torchrl.utils import hydra_app
from parkour_torchrl.utils.hydra_app import FailedJob, SweepReport, recipe_help, register_recipe_help, sweep_job
from tests.recipes.recipe_helpers import ROOT


def _help(config_name, doc=None, *overrides):
    register_configs()
    register_recipe_help(doc, RECIPE_SECTIONS[config_name])
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3", job_name=config_name):
        cfg = compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    return recipe_help(cfg)


def _entry(text, field):
    """A field's lines of the help: its own and the wrapped ones below it, joined."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"  {field}="))
    end = next((i for i in range(start + 1, len(lines)) if not lines[i].startswith("    ")), len(lines))
    return " ".join(ln.strip() for ln in lines[start:end])


def _groups(text):
    section = text.split("== Config groups (group=option) ==")[1].split("==")[0]
    return {line.split(":")[0].strip() for line in section.splitlines() if line.strip()}


def test_the_student_help_lists_only_its_groups_and_describes_its_fields():
    text = _help("student", "Phase 2: distil the depth student.\n\n    python recipes/student.py\n")
    assert text.startswith("Phase 2: distil the depth student.\n\n  python recipes/student.py")
    assert _groups(text) == {"env", "logger"}  # conf/model is the teacher's
    assert "  env: paper, small  (selected: small)" in text
    teacher = _entry(text, "teacher")
    assert "a teacher checkpoint" in teacher and "[a non-empty string or null]" in teacher
    assert "[one of ('l2', 'l1', 'smooth_l1')]" in text  # algo.loss_function, from DAggerConfig
    assert "$" not in text.replace("$$", "")  # Hydra reads the text as a string.Template


def test_the_teacher_help_follows_the_chosen_groups_and_the_merge_order():
    text = _help("ppo_teacher")
    assert _groups(text) == {"env", "model", "algo", "logger"}
    assert "model: custom, mlp_large, mlp_medium, mlp_small, mlp_xl, moe  (selected: moe)" in text
    line = _entry(text, "algo.velocity_lr")
    assert "its own Adam" in line and "[a finite number > 0]" in line  # PPOConfig's, under algo/small.yaml
    paper = _help("ppo_teacher", None, "env=paper", "algo=paper")
    assert "  algo: paper, small  (selected: paper)" in paper
    # env/small.yaml's reason for its num_envs is not shown for env/paper.yaml's value
    assert "EP 6144" not in _entry(paper, "env.num_envs")


def test_fields_the_yaml_leaves_to_the_dataclasses_are_described_by_them():
    text = _help("ppo_teacher")
    delay = _entry(text, "env.goal_reach_delay_s")  # no YAML sets it: ParkourEnvConfig's docstring and rule
    assert "the next goal activates after the goal has been reached this long" in delay and "[a finite number >= 0]" in delay
    assert "EP 6144" in _entry(text, "env.num_envs")  # a YAML comment (why small departs) comes first
    assert "sliding friction coefficient" in _entry(text, "env.randomization.friction")
    student = _help("student")
    assert "the depth GRU's hidden size" in _entry(student, "student.hidden_size")


@pytest.mark.parametrize("name", ["evaluate", "export", "analyze_experts"])
def test_every_recipe_config_has_the_described_help(name):
    text = _help(name)
    assert "== Config groups" not in text  # these compose no group
    assert _entry(text, "checkpoint").split(None, 1)[1].startswith("required:")


def test_a_sweep_job_refused_for_bad_input_returns_instead_of_ending_the_sweep(monkeypatch, capsys):
    @sweep_job
    def main(cfg):
        hydra_app.report_error("demo", f"algo.lr must be a finite number > 0, got {cfg['lr']}")
        raise SystemExit(2)

    with pytest.raises(SystemExit):  # a single run exits as before
        main({"lr": -1})
    monkeypatch.setattr(hydra_app, "in_multirun", lambda: True)
    assert main({"lr": -1}) == FailedJob(2, "demo: error: algo.lr must be a finite number > 0, got -1")
    assert capsys.readouterr().err.count("demo: error: algo.lr") == 2  # the job's line, each time

    @sweep_job
    def interrupted(cfg):
        raise SystemExit(143)  # SIGTERM: the whole sweep stops

    with pytest.raises(SystemExit):
        interrupted({})


def test_the_sweep_report_names_the_failed_jobs_by_what_sets_them_apart(capsys):
    from types import SimpleNamespace

    def job(num, lr, result):
        return SimpleNamespace(status=SimpleNamespace(name="COMPLETED"), overrides=["model=mlp_small", f"algo.lr={lr}"],
                               return_value=result, hydra_cfg={"hydra": {"job": {"num": num, "name": "ppo_teacher"}}})

    report = SweepReport()
    report.on_multirun_start(config=None)
    report.on_job_end(config=None, job_return=job(0, -1, FailedJob(2, "ppo_teacher: error: bad lr")))
    report.on_job_end(config=None, job_return=job(1, 0.001, {"history": []}))
    with pytest.raises(SystemExit) as stop:
        report.on_multirun_end(config=None)
    assert stop.value.code == 2
    assert capsys.readouterr().err == "ppo_teacher: 1 of 2 sweep jobs failed: #0 (algo.lr=-1): ppo_teacher: error: bad lr\n"
    report.on_multirun_start(config=None)
    report.on_job_end(config=None, job_return=job(1, 0.001, {"history": []}))
    report.on_multirun_end(config=None)  # nothing failed: Hydra's own exit status
