"""recipes/analyze_experts.py on checkpoints of the teacher recipe's tiny smoke run."""

import json
import subprocess
import sys

import pytest

from parkour_torchrl.errors import ConfigError
from tests.recipes.recipe_helpers import ROOT, TINY, compose_config, load_recipe, train_tiny_teacher

recipe = load_recipe("analyze_experts")
SMALL = ["num_envs=6", "seconds=0.4", "box_envs=2", "box_seconds=0.4", "attribution_tokens=40"]


def _cfg(*overrides):
    return compose_config("analyze_experts", *overrides)


@pytest.fixture(scope="module")
def moe_checkpoint(tmp_path_factory):
    """checkpoints/last.pt of a 2-iteration MoE teacher run on 4 envs."""
    run_dir = tmp_path_factory.mktemp("moe_teacher")
    load_recipe("ppo_teacher").train(compose_config("ppo_teacher", "model=moe", *TINY), run_dir)
    return run_dir / "checkpoints" / "last.pt"


def test_writes_the_figures_and_the_json_of_a_moe_checkpoint(moe_checkpoint, tmp_path, capsys):
    report = recipe.analyze(_cfg(f"checkpoint={moe_checkpoint}", *SMALL), tmp_path)
    saved = json.loads((tmp_path / "experts.json").read_text())
    assert saved["model"] == "moe" and saved["iteration"] == 1 and (saved["num_experts"], saved["top_k"]) == (16, 4)
    for name in ("utilisation.png", "gate_series.png", "attribution.png", "attribution_rollout.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    overall = saved["utilisation"]["overall"]
    assert sum(overall["selection_rate"]) == pytest.approx(4.0) and overall["tokens"] <= 6 * 20
    assert list(saved["utilisation"]["by_group"]) == ["box", "step", "gap", "hurdle", "pads", "flat"]  # small.yaml
    trial = saved["box_trial"]
    assert trial["box_height"] == 0.32 and len(trial["gates"]) == trial["steps_plotted"] and len(trial["contacts"][0]) == 4
    assert len(trial["outcomes"]) == 2 and not any(o["success"] for o in trial["outcomes"])  # 0.4 s: not over the box
    for data in ("box_trial", "training_env"):
        gate = saved["attribution"][data]["gate"]["by_component"]
        assert list(gate) == ["proprio", "heading", "perception_latent", "phys_latent", "robot_latent",
                              "proprio_history"]
        assert all(len(values) == 16 for values in gate.values())
    assert saved["attribution"]["training_env"]["num_tokens"] == 40
    assert report["utilisation"] == saved["utilisation"]
    out = capsys.readouterr().out
    assert "| expert | used (all) | share (all) | used (box) |" in out and "mean |d gate / d input|" in out


def test_a_checkpoint_without_a_moe_is_refused_before_any_env_is_built(tmp_path, monkeypatch):
    mlp = train_tiny_teacher(tmp_path / "mlp")

    def no_build(*args, **kwargs):
        raise AssertionError("no env may be built")

    monkeypatch.setattr(recipe, "ParkourEnv", no_build)
    with pytest.raises(ConfigError, match=rf"^checkpoint {mlp} holds a 'mlp_small' actor without a SparseMoE; "
                                          r"the expert analysis needs a MoE actor"):
        recipe.analyze(_cfg(f"checkpoint={mlp}"), tmp_path / "run")


def test_settings_are_checked_before_the_checkpoint_is_read(tmp_path):
    with pytest.raises(ConfigError, match="^checkpoint must be a checkpoint path"):
        recipe.analyze(_cfg(), tmp_path)
    with pytest.raises(ConfigError, match="^box_height must be a finite number > 0, got -0.1"):
        recipe.analyze(_cfg("checkpoint=/nonexistent/last.pt", "box_height=-0.1"), tmp_path)
    with pytest.raises(ConfigError, match=r"^levels must be one of \('initial', 'spread'\), got 'top'"):
        recipe.analyze(_cfg("checkpoint=/nonexistent/last.pt", "levels=top"), tmp_path)


def _run(*args, tmp_path):
    return subprocess.run([sys.executable, str(ROOT / "recipes" / "analyze_experts.py"), *args,
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, cwd=ROOT)


def test_a_missing_checkpoint_is_a_one_line_error(tmp_path):
    missing = tmp_path / "nowhere" / "last.pt"
    proc = _run(f"checkpoint={missing}", tmp_path=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"analyze_experts: error: no checkpoint at {missing}"
    assert not (tmp_path / "run" / "experts.json").exists()


def test_an_unknown_option_is_a_one_line_error_naming_the_allowed_ones(tmp_path):
    proc = _run("checkpoint=x.pt", "box_hieght=0.2", tmp_path=tmp_path)
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert "\n" not in line and line.startswith("analyze_experts: error: unknown option 'box_hieght' (in 'box_hieght=0.2'); "
                                                "allowed: checkpoint, seconds,")
    assert "box_height" in line


def test_check_options_lets_hydras_own_settings_and_flags_through():
    allowed = ["checkpoint", "seconds"]
    recipe.check_options(["seconds=1", "hydra.run.dir=/tmp/x", "+hydra/job_logging=none", "--cfg", "job"], allowed)
    with pytest.raises(ConfigError, match=r"^unknown option 'extra' \(in '\+extra=1'\); allowed: checkpoint, seconds$"):
        recipe.check_options(["+extra=1"], allowed)


@pytest.mark.slow
def test_a_student_checkpoint_is_analysed_on_its_camera_env(moe_checkpoint, tmp_path):
    student_tiny = ["env.num_envs=4", "algo.steps_per_env=6", "student.hidden_size=32", "seed=0", "logger=csv",
                    "algo.max_iterations=1"]
    load_recipe("student").train(compose_config("student", f"teacher={moe_checkpoint}", *student_tiny), tmp_path / "s")
    report = recipe.analyze(_cfg(f"checkpoint={tmp_path / 's' / 'checkpoints' / 'last.pt'}", *SMALL), tmp_path / "run")
    assert report["kind"] == "student" and report["model"] == "moe"
    assert sum(report["utilisation"]["overall"]["selection_rate"]) == pytest.approx(4.0)
    assert (tmp_path / "run" / "gate_series.png").exists()
