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
    cfg = _cfg("evaluate", f"checkpoint={checkpoint}", "suite=[locomotion]", "seconds=1.0", "num_envs=6")
    report = evaluate_recipe.evaluate(cfg, tmp_path)
    saved = json.loads((tmp_path / "locomotion.json").read_text())
    assert saved == json.loads(json.dumps({k: report[k] for k in ("checkpoint", "iteration", "model", "kind")}
                                          | report["locomotion"]))
    assert json.loads((tmp_path / "evaluation.json").read_text()) == json.loads(json.dumps(report))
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
    missing = "checkpoint=/nonexistent/last.pt"
    with pytest.raises(ConfigError, match=r"^suite must be a non-empty list of \('locomotion', 'parkour', 'box'\)"
                                          r" without repeats, got \['box', 'stairs'\]"):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "suite=[box,stairs]"), tmp_path)
    with pytest.raises(ConfigError, match="^trials must be an integer >= 1, got 0"):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "trials=0"), tmp_path)
    with pytest.raises(ConfigError, match="^box_height must be a finite number > 0, got -0.3"):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "box_height=-0.3"), tmp_path)
    with pytest.raises(ConfigError, match="^disable_noise must be true or false, got 'yes'"):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "disable_noise=yes"), tmp_path)
    with pytest.raises(ConfigError, match=r"^video=true films a box trial: suite must include box"):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "video=true", "suite=[parkour]"), tmp_path)
    with pytest.raises(ConfigError, match="^video_trial must be below trials=20, got 20"):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "video=true", "video_trial=20"), tmp_path)
    with pytest.raises(ConfigError, match="^unknown option 'trails'; the options are checkpoint, suite, "):
        evaluate_recipe.evaluate(_cfg("evaluate", missing, "+trails=20"), tmp_path)


def test_an_unknown_option_on_the_command_line_is_a_one_line_error(tmp_path):
    # Hydra's own message for a key not in the config spans lines; the recipe's is one
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), "checkpoint=/nonexistent/last.pt",
                           "trails=20", f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("evaluate: error: unknown option 'trails'; the options are checkpoint, suite, ")
    assert len(proc.stderr.strip().splitlines()) == 1


def test_command_line_flags_are_known_or_refused():
    evaluate_recipe._check_override_keys(["--video", "trials=3", "+seed=1", "hydra.run.dir=x", "--cfg", "job"])
    with pytest.raises(ConfigError, match="^unknown flag '--vidoe'; the flags are --video, "):
        evaluate_recipe._check_override_keys(["--vidoe"])
    with pytest.raises(ConfigError, match="^unknown option 'box'; the options are "):
        evaluate_recipe._check_override_keys(["box.height=0.1"])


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
    reports = [evaluate_recipe.evaluate(_cfg("evaluate", f"checkpoint={path}", "suite=[locomotion]", "seconds=0.5",
                                             "num_envs=4"), tmp_path / name)
               for name, path in (("full", checkpoint), ("weights", weights))]
    assert reports[0]["locomotion"]["results"] == reports[1]["locomotion"]["results"]


def test_the_parkour_and_box_suites_report_per_tile_and_per_trial_and_draw_their_plots(checkpoint, tmp_path, capsys):
    cfg = _cfg("evaluate", f"checkpoint={checkpoint}", "suite=[parkour,box]", "seconds=0.2", "per_tile=1",
               "trials=3", "box_time_limit=0.3", "box_height=0.1")
    report = evaluate_recipe.evaluate(cfg, tmp_path)
    assert "locomotion" not in report and not (tmp_path / "locomotion.json").exists()
    parkour = report["parkour"]["results"]
    assert set(parkour) == {"policy", "policy, flat scandots", "zero actions"}
    tiles = [(t["terrain_type"], t["row"]) for t in parkour["policy"]["by_tile"]]
    # the tiny teacher's training grid (small.yaml): 4 rows x 6 types, one env on each tile
    assert len(tiles) == 24 and len(set(tiles)) == 24 and report["parkour"]["env"]["num_envs"] == 24
    box = report["box"]["results"]
    for result in box.values():
        assert result["box_height"] == 0.1 and result["noise"] is True and len(result["trials"]) == 3
        assert result["summary"]["trials"] == 3 and 0.0 <= result["summary"]["interval"][0] <= result["summary"]["interval"][1]
    # zero actions on the same seed: the same trials (same spawn, same physics) as the policy's, standing still
    assert all(not t["success"] and not t["reached_top"] for t in box["zero actions"]["trials"])
    assert (tmp_path / "parkour.png").stat().st_size > 0 and (tmp_path / "box.png").stat().st_size > 0
    out = capsys.readouterr().out
    assert "| gap | 2 | policy | 1 |" in out and "| zero actions | 0.10 | on | 3 | 0% |" in out
    assert not any(t["past_box"] for t in box["zero actions"]["trials"])


def test_video_writes_an_mp4_of_the_first_box_trial(checkpoint, tmp_path):
    import cv2

    cfg = _cfg("evaluate", f"checkpoint={checkpoint}", "suite=[box]", "box_time_limit=0.2",
               "video=true", "video_size=[64,48]", "disable_noise=true", "video_trial=1", "trials=2")
    report = evaluate_recipe.evaluate(cfg, tmp_path)
    assert report["box"]["results"]["policy"]["noise"] is False
    capture = cv2.VideoCapture(str(tmp_path / "box_trial.mp4"))
    frames = 0
    while capture.read()[0]:
        frames += 1
    assert frames == 10  # 0.2 s at 50 Hz, one frame a policy step


def test_flags_become_overrides():
    assert evaluate_recipe._flags_as_overrides(["--video", "trials=3", "--disable_noise"]) == [
        "video=true", "trials=3", "disable_noise=true"]


# ------------------------------------------------------------------ issue 24: what is done is written
def test_a_video_size_the_writer_cannot_take_is_refused_before_anything_runs():
    with pytest.raises(ConfigError, match=r"^video_size must be \[width, height\] in pixels, two integers >= 16"):
        evaluate_recipe.check_options(_cfg("evaluate", "checkpoint=x.pt", "video_size=[1,1]"))


def test_each_suite_is_written_as_it_finishes_and_an_interrupt_keeps_them(checkpoint, tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C (or SIGTERM) during the second suite

    monkeypatch.setattr(evaluate_recipe, "_parkour", interrupted)
    cfg = _cfg("evaluate", f"checkpoint={checkpoint}", "suite=[locomotion,parkour]", "seconds=0.5", "num_envs=2")
    report = evaluate_recipe.evaluate(cfg, tmp_path)
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["completed"] == ["locomotion"] and saved["interrupted"] == "parkour" and report["interrupted"] == "parkour"
    assert saved["locomotion"]["results"]["policy"]["num_envs"] == 2
    assert "interrupted during parkour:" in capsys.readouterr().out
