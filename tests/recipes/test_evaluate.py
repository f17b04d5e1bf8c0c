"""recipes/evaluate.py on a checkpoint of the teacher recipe's tiny smoke run."""

import json
import subprocess
import sys

import pytest

from parkour_torchrl.errors import ConfigError
from tests.recipes.recipe_helpers import ROOT, compose_config, load_recipe, load_script, train_tiny_teacher

evaluate_recipe = load_recipe("evaluate")
_cfg = compose_config


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """checkpoints/last.pt of a 2-iteration teacher run on 4 envs."""
    return train_tiny_teacher(tmp_path_factory.mktemp("teacher"))


def test_evaluates_policy_and_zero_actions_on_the_same_envs_and_writes_the_json(checkpoint, tmp_path, capsys):
    cfg = _cfg("evaluate", f"checkpoint={checkpoint}", "seconds=1.0", "num_envs=6")
    report = evaluate_recipe.evaluate(cfg, tmp_path)
    saved = json.loads((tmp_path / "locomotion.json").read_text())
    assert saved == json.loads(json.dumps(report))
    assert saved["model"] == "mlp_small" and saved["iteration"] == 1 and saved["env"]["num_envs"] == 6
    policy, zero = saved["results"]["policy"], saved["results"]["zero actions"]
    for result in (policy, zero):
        assert result["num_envs"] == 6 and result["seconds"] == pytest.approx(1.0)
        assert {"forward_distance", "fall_fraction", "time_survived"} <= result["mean"].keys()
    for key in ("terrain_type", "terrain_row", "terrain_col"):
        assert policy["per_env"][key] == zero["per_env"][key]
    assert policy["per_env"]["terrain_type"] == ["box", "step", "gap", "hurdle", "pads", "flat"]  # small.yaml's columns
    out = capsys.readouterr().out
    assert "| all | policy | 6 |" in out and "| all | zero actions | 6 |" in out and "| flat | policy | 1 |" in out


def test_settings_are_checked_before_the_checkpoint_is_read(tmp_path):
    with pytest.raises(ConfigError, match="^checkpoint must be a checkpoint path"):
        evaluate_recipe.evaluate(_cfg("evaluate"), tmp_path)
    with pytest.raises(ConfigError, match="^seconds must be a finite number > 0, got -1"):
        evaluate_recipe.evaluate(_cfg("evaluate", "checkpoint=/nonexistent/last.pt", "seconds=-1"), tmp_path)
    with pytest.raises(ConfigError, match="^levels must be one of"):
        evaluate_recipe.evaluate(_cfg("evaluate", "checkpoint=/nonexistent/last.pt", "levels=top"), tmp_path)


def test_a_missing_checkpoint_is_a_one_line_error(tmp_path):
    missing = tmp_path / "nowhere" / "last.pt"
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"checkpoint={missing}",
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"evaluate: error: no checkpoint at {missing}"
    assert not (tmp_path / "run" / "locomotion.json").exists()


def test_a_checkpoint_without_its_training_config_is_refused(tmp_path):
    from parkour_torchrl.modules.teacher import TeacherModel
    from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint

    path = save_checkpoint(make_training_checkpoint(iteration=0, model=TeacherModel("mlp_small"), optimizers={}),
                           tmp_path / "last.pt")
    with pytest.raises(ConfigError, match=r"has no saved config\['env'\]"):
        evaluate_recipe.evaluate(_cfg("evaluate", f"checkpoint={path}"), tmp_path)


def test_a_weights_only_copy_evaluates_as_the_full_checkpoint(checkpoint, tmp_path):
    weights = load_script("weights_only").main([str(checkpoint), str(tmp_path / "teacher.pt")])
    assert weights.stat().st_size < checkpoint.stat().st_size
    reports = [evaluate_recipe.evaluate(_cfg("evaluate", f"checkpoint={path}", "seconds=0.5", "num_envs=4"),
                                        tmp_path / name)
               for name, path in (("full", checkpoint), ("weights", weights))]
    assert reports[0]["results"] == reports[1]["results"]
