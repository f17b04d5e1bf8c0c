"""The DAgger student recipe, through Hydra's compose API, from a teacher trained in a fixture."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from parkour_torchrl.errors import CheckpointError, CheckpointNotFoundError, ConfigError
from parkour_torchrl.modules.student import StudentModel
from parkour_torchrl.utils import load_checkpoint, newest_teacher_checkpoint, resume_config
from parkour_torchrl.utils.recipe_config import check_student_config
from tests.recipes.recipe_helpers import ROOT, compose_config, interrupted_on_call, load_recipe, train_tiny_teacher

TINY = ["env.num_envs=4", "algo.steps_per_env=6", "student.hidden_size=32", "seed=0", "logger=csv"]

recipe = load_recipe("student")
_cfg = compose_config


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    """checkpoints/last.pt of a 2-iteration teacher run on 4 envs."""
    return train_tiny_teacher(tmp_path_factory.mktemp("teacher"))


@pytest.fixture
def no_env(monkeypatch):
    """Fails the test if the recipe builds an env (the checks must come first)."""

    def refuse(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(recipe, "ParkourEnv", refuse)


def test_smoke_run_writes_checkpoint_csv_and_curves(teacher, tmp_path):
    result = recipe.train(_cfg("student", f"teacher={teacher}", "env.num_envs=8", "algo.max_iterations=2", "seed=0",
                               "logger=csv"), tmp_path)
    assert len(result["history"]) == 2 and result["teacher"] == str(teacher)
    for row in result["history"]:
        for key in ("train/loss_action", "train/loss_yaw", "train/grad_norm", "train/yaw_ok_fraction",
                    "rollout/reward", "time/steps_per_s"):
            assert torch.isfinite(torch.tensor(row[key])), key
        assert "train/loss_moe_aux" not in row  # an MLP teacher, so an MLP student
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["iteration"] == 1 and ckpt["model_config"]["kind"] == "student"
    assert ckpt["config"]["teacher"] == str(teacher) and ckpt["config"]["env"]["depth_camera"] is True
    assert set(ckpt["extra"]) == {"teacher_config", "teacher_model"}
    student = StudentModel.from_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert student.name == "mlp_small"
    scalars = tmp_path / "csv" / "student" / "scalars"
    assert (scalars / "train" / "loss_action.csv").read_text().count("\n") == 2
    assert (tmp_path / "learning_curves.png").stat().st_size > 5000


def test_the_student_learns_and_the_teacher_is_unchanged(teacher, tmp_path):
    result = recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=6"), tmp_path)
    losses = [row["train/loss_action"] for row in result["history"]]
    assert min(losses[-2:]) < losses[0]
    saved = load_checkpoint(tmp_path / "checkpoints" / "last.pt")["extra"]["teacher_model"]
    for key, value in load_checkpoint(teacher)["model"].items():
        assert torch.equal(saved[key], value), key


def _resume(run_dir, *overrides):
    cfg = resume_config(_cfg("student", *overrides), list(overrides), ["env", "logger"])
    return recipe.train(cfg, run_dir)


def test_resume_continues_with_the_stored_teacher_and_config(teacher, tmp_path):
    run = tmp_path / "run"
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=2"), run)
    last = run / "checkpoints" / "last.pt"
    resumed = _resume(run, f"resume={last}", "algo.max_iterations=3")
    assert resumed["start_iteration"] == 2 and len(resumed["history"]) == 1
    ckpt = load_checkpoint(last)
    assert ckpt["iteration"] == 2 and ckpt["config"]["env"]["num_envs"] == 4 and ckpt["config"]["teacher"] == str(teacher)
    assert (run / "csv" / "student" / "scalars" / "train" / "loss_action.csv").read_text().count("\n") == 3
    done = _resume(run, f"resume={last}", "algo.max_iterations=3")
    assert done["stopped"] == "complete" and not done["history"]
    with pytest.raises(ConfigError, match="a resumed run keeps its teacher"):
        _resume(run, f"resume={last}", "algo.max_iterations=4", f"teacher={tmp_path}/other.pt")


def test_a_missing_corrupt_or_non_teacher_checkpoint_fails_before_any_env_naming_it(teacher, tmp_path, no_env):
    missing = tmp_path / "missing" / "last.pt"
    with pytest.raises(CheckpointNotFoundError, match=f"no teacher checkpoint at {missing}"):
        recipe.train(_cfg("student", f"teacher={missing}", *TINY), tmp_path / "a")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(teacher.read_bytes()[:4096])
    with pytest.raises(CheckpointError, match=f"checkpoint {corrupt} cannot be read"):
        recipe.train(_cfg("student", f"teacher={corrupt}", *TINY), tmp_path / "b")
    not_a_model = tmp_path / "not_a_model.pt"
    torch.save({"iteration": 3}, not_a_model)
    with pytest.raises(CheckpointError, match=f"{not_a_model} is not a teacher checkpoint"):
        recipe.train(_cfg("student", f"teacher={not_a_model}", *TINY), tmp_path / "c")


def test_a_student_checkpoint_is_not_a_teacher(teacher, tmp_path):
    run = tmp_path / "run"
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=1"), run)
    student = run / "checkpoints" / "last.pt"
    with pytest.raises(CheckpointError, match=f"{student} is a student checkpoint, not a teacher"):
        recipe.train(_cfg("student", f"teacher={student}", *TINY), tmp_path / "b")
    with pytest.raises(CheckpointError, match=f"{teacher} is not a student checkpoint"):
        recipe.train(_cfg("student", f"resume={teacher}", *TINY), tmp_path / "c")


def test_without_teacher_the_newest_teacher_run_is_used_and_none_is_one_line(teacher, tmp_path, monkeypatch, no_env,
                                                                             capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^teacher is not set and there is no outputs/ppo_teacher/\*/\*/checkpoints/"
                                          r"last.pt to default to; train one with `python recipes/ppo_teacher.py"):
        recipe.train(_cfg("student", *TINY), tmp_path / "run")
    paths = []
    for i, name in enumerate(["moe/2026-01-01_00-00-00", "mlp_small/2026-01-02_00-00-00"]):
        path = tmp_path / "outputs" / "ppo_teacher" / name / "checkpoints" / "last.pt"
        path.parent.mkdir(parents=True)
        path.write_bytes(teacher.read_bytes())
        os.utime(path, (time.time() - 100 * (1 - i), time.time() - 100 * (1 - i)))
        paths.append(path)
    assert newest_teacher_checkpoint() == Path("outputs/ppo_teacher/mlp_small/2026-01-02_00-00-00/checkpoints/last.pt")
    os.utime(paths[0], (time.time() + 100, time.time() + 100))  # now the first is the newest
    assert newest_teacher_checkpoint().parts[2] == "moe"
    with pytest.raises(AssertionError, match="an env was built"):  # the default teacher loaded
        recipe.train(_cfg("student", *TINY), tmp_path / "run")
    assert "teacher: outputs/ppo_teacher/moe/2026-01-01_00-00-00/checkpoints/last.pt (mlp_small)" in capsys.readouterr().out


@pytest.mark.parametrize("override, field", [("algo.lr=0", "algo.lr"), ("env.num_envs=0", "env.num_envs"),
                                             ("depth_mode=noisy", "depth_mode"), ("env.depth_camera=false", "env.depth_camera"),
                                             ("student.yaw_threshold=-1", "student.yaw_threshold"),
                                             ("teacher_physics=scandots", "teacher_physics")])
def test_nonsense_values_fail_before_anything_is_read(tmp_path, override, field, no_env):
    with pytest.raises(ConfigError, match=f"^{field} must be"):
        recipe.train(_cfg("student", f"teacher={tmp_path}/never_read.pt", override), tmp_path)


def test_defaults_are_eps_dagger_settings():
    cfg = _cfg("student")
    assert cfg.algo.lr == 1e-3 and cfg.algo.max_grad_norm == 1.0 and cfg.student.hidden_size == 512
    assert cfg.student.yaw_threshold == 0.6 and cfg.depth_mode == "train" and cfg.noise is True
    assert cfg.env.depth_camera is True and cfg.teacher is None and cfg.logger.kind == "wandb"
    assert cfg.teacher_physics == "privileged"


def test_bad_teacher_from_the_command_line_is_one_line_and_exit_status_2(tmp_path):
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    missing = tmp_path / "missing.pt"
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / "student.py"), f"teacher={missing}",
                          f"hydra.run.dir={tmp_path}/run"], capture_output=True, text=True, cwd=tmp_path, env=env,
                         timeout=300)
    assert out.returncode == 2
    assert out.stderr.strip() == f"student: error: no teacher checkpoint at {missing}"


def test_ctrl_c_stops_cleanly_and_max_minutes_stops_after_its_iteration(teacher, tmp_path, monkeypatch, capsys):
    real_update, closed = recipe.dagger_update, []
    monkeypatch.setattr(recipe, "dagger_update", interrupted_on_call(real_update))
    monkeypatch.setattr(recipe, "close_loggers", lambda loggers: closed.append(loggers))
    result = recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=5", "checkpoint.every=1"),
                          tmp_path / "a")
    assert result["stopped"] == "interrupted" and len(result["history"]) == 1 and closed
    assert load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")["iteration"] == 0
    assert (tmp_path / "a" / "learning_curves.png").is_file()
    assert "continue with: python recipes/student.py resume=" in capsys.readouterr().out
    monkeypatch.setattr(recipe, "dagger_update", real_update)
    result = recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=50",
                               "algo.max_minutes=1e-6"), tmp_path / "b")
    assert result["stopped"] == "time_limit" and len(result["history"]) == 1


def test_evaluate_a_student_checkpoint_against_its_teacher_constant_depth_and_zero_actions(teacher, tmp_path):
    run = tmp_path / "run"
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=1"), run)
    report = load_recipe("evaluate").evaluate(_cfg("evaluate", f"checkpoint={run}/checkpoints/last.pt", "seconds=0.2",
                                                   "suite=[locomotion]"), tmp_path / "eval")
    locomotion = report["locomotion"]  # the evaluate recipe's locomotion suite: its env and results
    assert report["kind"] == "student" and report["model"] == "mlp_small" and locomotion["env"]["depth_camera"] is True
    results = locomotion["results"]
    assert list(results) == ["student", "teacher", "student, constant depth", "zero actions"]
    for result in results.values():
        assert result["num_envs"] == 4 and {"forward_distance", "fall_fraction"} <= result["mean"].keys()
    assert results["student"]["per_env"]["terrain_col"] == results["teacher"]["per_env"]["terrain_col"]
    # a run's snapshots: the student and its ablation only, on the same envs
    report = load_recipe("evaluate").evaluate(_cfg("evaluate", f"checkpoint={run}/checkpoints/last.pt", "seconds=0.2",
                                                   "suite=[locomotion]", "baselines=false"), tmp_path / "eval2")
    again = report["locomotion"]["results"]
    assert list(again) == ["student", "student, constant depth"]
    assert again["student"]["per_env"] == results["student"]["per_env"]


# ------------------------------------------------------------------ issue 24: a resume names the setting it cannot change
def test_a_resume_refuses_a_changed_network_or_noise_setting_in_one_line(teacher, tmp_path, monkeypatch):
    run = tmp_path / "run"
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=1"), run)
    last = run / "checkpoints" / "last.pt"

    def refuse(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(recipe, "ParkourEnv", refuse)
    for override, message in (("student.hidden_size=64", "student.hidden_size=32, not student.hidden_size=64"),
                              ("noise=false", "noise=True, not noise=False"),
                              ("depth_mode=deploy", "depth_mode='train', not depth_mode='deploy'")):
        with pytest.raises(ConfigError, match=f"{last} was trained with {message}: a resumed run keeps it"):
            _resume(run, f"resume={last}", "algo.max_iterations=2", override)


def test_a_camera_too_small_for_the_depth_pipeline_is_one_line_before_any_env(teacher, tmp_path, no_env):
    with pytest.raises(ConfigError, match=r"^env\.depth_camera \{height: 60, width: 80\} is too small for the depth "
                                          r"pipeline: .* needs height >= 74 and width >= 112$"):
        recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "env.depth_camera={height: 60, width: 80}"),
                     tmp_path)


# ------------------------------------------------------------------ issue 23: DAgger at the camera's speed, checkpoints, heading
def test_the_update_runs_on_update_threads(teacher, tmp_path, monkeypatch):
    real_update, seen = recipe.dagger_update, []

    def record(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return real_update(*args, **kwargs)

    monkeypatch.setattr(recipe, "dagger_update", record)
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=1", "torch_threads=1",
                      "update_threads=2"), tmp_path)
    assert seen == [2] and torch.get_num_threads() == 1  # the collection's count put back


def test_the_resumable_checkpoint_is_written_on_the_cadence_with_a_weights_only_student_beside_it(teacher, tmp_path,
                                                                                                  monkeypatch):
    real_save, saved = recipe.save_on_main_rank, []

    def record(ctx, env, iteration, *args, **kwargs):
        saved.append(iteration)
        return real_save(ctx, env, iteration, *args, **kwargs)

    monkeypatch.setattr(recipe, "save_on_main_rank", record)
    run = tmp_path / "run"
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=5", "checkpoint.every=2",
                      "checkpoint.snapshot_every=4"), run)
    assert saved == [1, 3, 4]  # the cadence and the run's end, not every iteration
    ckpts = run / "checkpoints"
    # the 133 MB snapshots on their own, sparser cadence
    assert sorted(p.name for p in ckpts.glob("*.pt")) == ["iter_000004.pt", "last.pt", "student.pt"]
    heavy, light = load_checkpoint(ckpts / "last.pt"), load_checkpoint(ckpts / "student.pt")
    assert heavy["iteration"] == light["iteration"] == 4 and light["weights_only"] and "optimizers" not in light
    assert (ckpts / "student.pt").stat().st_size < 0.5 * (ckpts / "last.pt").stat().st_size
    student = StudentModel.from_checkpoint(ckpts / "student.pt")
    for key, value in student.state_dict().items():
        assert torch.equal(value, heavy["model"][key]), key
    resumed = _resume(run, f"resume={ckpts / 'last.pt'}", "algo.max_iterations=6")
    assert resumed["start_iteration"] == 5 and len(resumed["history"]) == 1
    assert load_checkpoint(ckpts / "student.pt")["iteration"] == 5


def test_a_snapshot_cadence_that_the_saves_never_reach_is_refused():
    with pytest.raises(ConfigError, match=r"snapshot_every must be a multiple of checkpoint.every \(10\), got 25"):
        check_student_config({"checkpoint": {"every": 10, "snapshot_every": 25}})
    built = check_student_config({"checkpoint": {"every": 10, "snapshot_every": 500}})
    assert built["checkpoint"].snapshot_cadence == 500


def test_the_teacher_acts_first_and_the_heldout_yaw_error_is_logged_beside_predicting_zero(teacher, tmp_path,
                                                                                          monkeypatch):
    from parkour_torchrl.modules.student import YAW_ESTIMATE_KEY

    real_update, batches = recipe.dagger_update, []

    def record(batch, loss, *args, **kwargs):
        batches.append((batch["action"].clone(), loss.label(batch.clone()).clone(), batch[YAW_ESTIMATE_KEY].clone(),
                        batch["heading"].clone()))
        return real_update(batch, loss, *args, **kwargs)

    monkeypatch.setattr(recipe, "dagger_update", record)
    result = recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=3",
                               "algo.teacher_act_iterations=2"), tmp_path)
    history = result["history"]
    assert [row["train/teacher_acts"] for row in history] == [1.0, 1.0, 0.0]
    for (action, label, _, _), teacher_acted in zip(batches, (True, True, False)):
        assert torch.allclose(action, label, atol=1e-6) == teacher_acted
    for row, (_, _, yaw, heading) in zip(history, batches):
        assert row["yaw_heldout/student_mse"] == pytest.approx(float((yaw - heading).pow(2).mean()), rel=1e-5)
        assert row["yaw_heldout/zero_mse"] == pytest.approx(float(heading.pow(2).mean()), rel=1e-5)
    scalars = tmp_path / "csv" / "student" / "scalars" / "yaw_heldout"
    assert {p.stem for p in scalars.glob("*.csv")} == {"student_mse", "zero_mse"}
    # and whether the CNN still tells its images apart: a fresh student's codes differ between frames
    assert all(row["depth_code/spread"] > 0 and 0 <= row["depth_code/saturated"] < 1 for row in history)
    assert (tmp_path / "csv" / "student" / "scalars" / "depth_code" / "spread.csv").is_file()


def test_the_cnn_trains_at_its_own_learning_rate_and_a_resume_keeps_whether_it_has_one(teacher, tmp_path, monkeypatch,
                                                                                      capsys):
    built = []
    real_adam = recipe.torch.optim.Adam

    def record(*args, **kwargs):
        built.append(real_adam(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(recipe.torch.optim, "Adam", record)
    run = tmp_path / "run"
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=1", "algo.image_lr=1e-4"), run)
    image, rest = built[-1].param_groups
    assert (image["name"], image["lr"], rest["lr"]) == ("image", 1e-4, 1e-3)  # the preset's CNN rate, EP's elsewhere
    assert sum(p.numel() for p in image["params"]) == 8010784  # EP's CNN, Linear(62400, 128) most of it
    last = run / "checkpoints" / "last.pt"
    _resume(run, f"resume={last}", "algo.max_iterations=2", "algo.image_lr=3e-5")
    assert [g["lr"] for g in built[-1].param_groups] == [3e-5, 1e-3]
    assert "algo.image_lr=3e-05 (the checkpoint was trained with 0.0001)" in capsys.readouterr().out
    with pytest.raises(ConfigError, match=r"was trained with algo.image_lr=3e-05, not algo.image_lr=None"):
        _resume(run, f"resume={last}", "algo.max_iterations=3", "algo.image_lr=null")
    # EP's one rate for everything, where it is asked for
    recipe.train(_cfg("student", f"teacher={teacher}", *TINY, "algo.max_iterations=1", "algo.image_lr=null"),
                 tmp_path / "ep")
    assert len(built[-1].param_groups) == 1
