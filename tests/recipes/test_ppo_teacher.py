"""The PPO teacher recipe, through Hydra's compose API."""

import os
import subprocess
import sys

import pytest
import torch
from hydra.errors import HydraException

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils import load_checkpoint, resume_config
from tests.objectives.parkour_env_double import ParkourEnvDouble
from tests.recipes.recipe_helpers import ROOT, TINY, compose_config, interrupted_on_call, load_recipe

recipe = load_recipe("ppo_teacher")


def _cfg(*overrides):
    return compose_config("ppo_teacher", *overrides)


@pytest.fixture
def env_double(monkeypatch):
    """Swap the MuJoCo env for the test double (episodes end exactly at iteration boundaries)."""

    def factory(num_envs, device, seed, **_):
        return ParkourEnvDouble(num_envs=num_envs, device=device, seed=seed, episode_length=8)

    monkeypatch.setattr(recipe, "ParkourEnv", factory)


@pytest.mark.parametrize("model", ["moe", "mlp_small"])
def test_smoke_run_writes_checkpoint_csv_and_curves(tmp_path, model):
    result = recipe.train(_cfg(f"model={model}", *TINY), tmp_path)
    assert len(result["history"]) == 2
    for row in result["history"]:
        for key in ("train/loss_objective", "train/loss_critic", "train/loss_roa", "train/loss_velocity",
                    "rollout/reward", "terrain/mean_level", "time/steps_per_s"):
            assert torch.isfinite(torch.tensor(row[key])), key
    assert ("train/loss_moe_aux" in result["history"][0]) == (model == "moe")
    assert ("moe/expert_00" in result["history"][0]) == (model == "moe")
    assert "train/loss_history" in result["history"][0]  # the ROA history update of iteration 0
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["iteration"] == 1
    assert ckpt["model_config"]["actor_name"] == model and ckpt["config"]["model"]["name"] == model
    scalars = tmp_path / "csv" / f"ppo_teacher_{model}" / "scalars"
    assert (scalars / "train" / "loss_objective.csv").read_text().count("\n") == 2
    assert any((scalars / "reward_terms").glob("*.csv"))
    assert (tmp_path / "learning_curves.png").stat().st_size > 5000


def test_resume_continues_exactly(tmp_path, env_double):
    common = ["model=moe", "noise=false", *TINY[:-3], "logger=csv", "algo.epochs=2", "algo.num_minibatches=2"]
    full = recipe.train(_cfg(*common, "algo.max_iterations=3"), tmp_path / "full")
    first = recipe.train(_cfg(*common, "algo.max_iterations=2"), tmp_path / "part")
    last = tmp_path / "part" / "checkpoints" / "last.pt"
    resumed = recipe.train(_cfg(*common, "algo.max_iterations=3", f"resume={last}"), tmp_path / "resumed")
    assert resumed["start_iteration"] == 2 and len(resumed["history"]) == 1
    assert len(first["history"]) == 2
    expected, got = full["history"][2], resumed["history"][0]
    for key in [k for k in expected if k.startswith(("train/", "rollout/", "episode/", "reward_terms/", "terrain/"))]:
        assert got[key] == pytest.approx(expected[key], rel=1e-5, abs=1e-7), key
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    assert a["iteration"] == b["iteration"] == 2
    for key in a["model"]:
        torch.testing.assert_close(a["model"][key], b["model"][key], rtol=1e-5, atol=1e-6)
    assert a["optimizers"]["ppo"]["param_groups"][0]["lr"] == pytest.approx(b["optimizers"]["ppo"]["param_groups"][0]["lr"])


def test_resume_into_another_model_names_both(tmp_path, env_double):
    recipe.train(_cfg("model=mlp_small", *TINY[:2], "algo.max_iterations=1", "logger=csv"), tmp_path / "a")
    last = tmp_path / "a" / "checkpoints" / "last.pt"
    with pytest.raises(ValueError, match="'mlp_small'.*'mlp_large'"):
        recipe.train(_cfg("model=mlp_large", *TINY[:2], "algo.max_iterations=2", "logger=csv", f"resume={last}"),
                     tmp_path / "b")


@pytest.mark.parametrize("override, field", [
    ("env.num_envs=0", "env.num_envs"), ("model.top_k=0", "model.top_k"), ("algo.max_iterations=0", "algo.max_iterations"),
    ("algo.gamma=2.0", "algo.gamma"), ("algo.clip_epsilon=-0.2", "algo.clip_epsilon"), ("noise=maybe", "noise"),
    ("algo.num_minibatches=1000", "algo.num_minibatches"), ("algo.lmbda=0", "algo.lmbda"),
    ("algo.adaptive_kl=1", "algo.adaptive_kl"), ("device=gpu", "device"), ("algo.final_lr=-1", "algo.final_lr"),
])
def test_nonsense_values_fail_before_anything_is_built(tmp_path, monkeypatch, override, field):
    def no_build(*args, **kwargs):
        raise AssertionError("nothing may be built")

    monkeypatch.setattr(recipe, "ParkourEnv", no_build)
    monkeypatch.setattr(recipe, "TeacherModel", no_build)
    with pytest.raises(ConfigError, match="^" + field.replace(".", r"\.")):
        recipe.train(_cfg("model=moe", *TINY[:1], override), tmp_path)


@pytest.mark.parametrize("group, bad", [("model", "transformer"), ("env", "nowhere")])
def test_unknown_group_choice_lists_the_options(group, bad):
    with pytest.raises(HydraException, match=r"(?s)Available options.*"):
        _cfg(f"{group}={bad}")


def test_defaults_are_the_cpu_preset_and_eps_hyperparameters_come_with_paper_scale():
    cfg = _cfg()
    assert cfg.model.name == "moe" and cfg.env.name == "small" and cfg.logger.kind == "wandb"
    assert cfg.logger.mode == "offline"
    small = cfg.algo
    assert (small.epochs, small.lr, small.adaptive_kl, small.init_action_std) == (2, 3e-4, False, 0.5)
    a = _cfg("env=paper").algo  # EP's LeggedRobotCfgPPO
    assert (a.steps_per_env, a.epochs, a.num_minibatches, a.lr, a.target_kl) == (24, 5, 4, 2e-4, 0.01)
    assert (a.adaptive_kl, a.init_action_std) == (True, 1.0)
    assert (a.clip_epsilon, a.entropy_coeff, a.critic_coeff, a.gamma, a.lmbda, a.max_grad_norm) == (
        0.2, 0.01, 1.0, 0.99, 0.95, 1.0)
    assert (a.roa_max_coeff, a.roa_start, a.roa_ramp, a.history_update_every) == (0.1, 2000, 3000, 20)
    assert _cfg("env=paper").env.num_envs == 6144


def _resume(run_dir, *overrides):
    """What ``main`` does: the checkpoint's config, with the command line's overrides on top."""
    cfg = resume_config(_cfg(*overrides), list(overrides), ["model", "env", "logger"])
    return recipe.train(cfg, run_dir), cfg


def _csv_rows(run_dir, model, name):
    text = (run_dir / "csv" / f"ppo_teacher_{model}" / "scalars" / f"{name}.csv").read_text()
    return [(int(a), float(b)) for a, b in (line.split(",")[:2] for line in text.splitlines())]


def _csv_steps(run_dir, model="moe"):
    text = (run_dir / "csv" / f"ppo_teacher_{model}" / "scalars" / "train" / "loss_objective.csv").read_text()
    return [int(line.split(",")[0]) for line in text.splitlines()]


def test_resume_takes_the_checkpoints_config_and_continues_its_csv(tmp_path, env_double):
    run = tmp_path / "run"
    recipe.train(_cfg("model=mlp_small", *TINY, "algo.lr=1e-3"), run)
    last = run / "checkpoints" / "last.pt"
    result, cfg = _resume(run, f"resume={last}", "algo.max_iterations=4")
    assert (cfg.model.name, cfg.env.num_envs, cfg.algo.steps_per_env, cfg.algo.lr) == ("mlp_small", 4, 8, 1e-3)
    assert cfg.algo.max_iterations == 4 and cfg.logger.kind == "csv"
    assert result["start_iteration"] == 2 and len(result["history"]) == 2
    assert _csv_steps(run, "mlp_small") == [0, 1, 2, 3]
    assert load_checkpoint(last)["iteration"] == 3
    # A second resume of the finished run says so and trains nothing.
    again, _ = _resume(run, f"resume={last}", "algo.max_iterations=4")
    assert again["stopped"] == "complete" and again["history"] == []


def test_resume_drops_csv_rows_of_an_iteration_never_checkpointed(tmp_path, env_double):
    run = tmp_path / "run"
    recipe.train(_cfg("model=moe", *TINY), run)
    scalars = run / "csv" / "ppo_teacher_moe" / "scalars" / "train" / "loss_objective.csv"
    scalars.write_text(scalars.read_text() + "2,0.5\n")  # logged, then killed before last.pt was written
    _resume(run, f"resume={run / 'checkpoints' / 'last.pt'}", "algo.max_iterations=3")
    assert _csv_steps(run) == [0, 1, 2]


def test_resuming_an_older_checkpoint_in_place_is_refused_and_a_branch_copies_the_csv(tmp_path, env_double):
    run = tmp_path / "run"
    recipe.train(_cfg("model=moe", *TINY[:2], "algo.max_iterations=3", "logger=csv", "checkpoint.every=1"), run)
    older = run / "checkpoints" / "iter_000001.pt"
    with pytest.raises(ConfigError, match=r"last\.pt is at iteration 2, newer than iter_000001\.pt \(iteration 0\)"):
        _resume(run, f"resume={older}")
    assert _csv_steps(run) == [0, 1, 2]  # untouched
    branch = tmp_path / "branch"
    result, _ = _resume(branch, f"resume={older}", "algo.max_iterations=2")
    assert result["start_iteration"] == 1 and _csv_steps(branch) == [0, 1]
    assert load_checkpoint(run / "checkpoints" / "last.pt")["iteration"] == 2


def test_ctrl_c_stops_cleanly_with_checkpoint_loggers_and_plot(tmp_path, env_double, monkeypatch):
    closed = []
    monkeypatch.setattr(recipe, "ppo_update", interrupted_on_call(recipe.ppo_update))
    monkeypatch.setattr(recipe, "close_loggers", lambda loggers: closed.append(loggers))
    result = recipe.train(_cfg("model=moe", *TINY[:2], "algo.max_iterations=5", "logger=csv"), tmp_path)
    assert result["stopped"] == "interrupted" and len(result["history"]) == 1
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["iteration"] == 0
    assert closed and (tmp_path / "learning_curves.png").is_file()
    assert not list((tmp_path / "checkpoints").glob(".*.tmp"))


def _run_recipe(*overrides, cwd):
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run([sys.executable, str(ROOT / "recipes" / "ppo_teacher.py"), *overrides],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_bad_input_from_the_command_line_is_one_line_and_a_non_zero_exit(tmp_path):
    out = _run_recipe("algo.gamma=2.0", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.strip() == "ppo_teacher: error: algo.gamma must be a number in (0, 1], got 2.0"
    out = _run_recipe(f"resume={tmp_path}/missing/checkpoints/last.pt", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.strip() == f"ppo_teacher: error: no checkpoint at {tmp_path}/missing/checkpoints/last.pt"


def test_resume_from_the_command_line_continues_in_the_checkpoints_folder(tmp_path):
    run = tmp_path / "outputs" / "run"
    tiny = ["model=mlp_small", "env.num_envs=4", "algo.steps_per_env=8", "algo.epochs=1", "algo.num_minibatches=2",
            "logger=csv"]
    first = _run_recipe(*tiny, "algo.max_iterations=1", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    resumed = _run_recipe(f"resume={run}/checkpoints/last.pt", "algo.max_iterations=2", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"resuming in {run} after iteration 0" in resumed.stdout
    assert _csv_steps(run, "mlp_small") == [0, 1]
    assert load_checkpoint(run / "checkpoints" / "last.pt")["config"]["env"]["num_envs"] == 4
    assert [p.name for p in (tmp_path / "outputs").iterdir()] == ["run"]  # no second run folder


def test_action_delay_switches_on_at_its_iteration_and_resumes_so(tmp_path, env_double):
    run = tmp_path / "run"
    common = ["model=mlp_small", *TINY[:2], "logger=csv", "algo.action_delay_from_iteration=2", "checkpoint.every=2"]
    first = recipe.train(_cfg(*common, "algo.max_iterations=3"), run)
    assert [row["env/action_delay"] for row in first["history"]] == [0.0, 0.0, 1.0]
    resumed, _ = _resume(tmp_path / "branch", f"resume={run / 'checkpoints' / 'iter_000002.pt'}",
                         "algo.max_iterations=4")
    assert [row["env/action_delay"] for row in resumed["history"]] == [1.0, 1.0]


def test_max_minutes_stops_after_the_iteration_that_passes_it(tmp_path, env_double, capsys):
    result = recipe.train(_cfg("model=mlp_small", *TINY[:2], "algo.max_iterations=50", "algo.max_minutes=1e-6",
                               "logger=csv"), tmp_path)
    assert result["stopped"] == "time_limit" and len(result["history"]) == 1
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["iteration"] == 0
    assert (tmp_path / "learning_curves.png").is_file()
    assert "resume=" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="algo.max_minutes"):
        recipe.train(_cfg("model=mlp_small", *TINY, "algo.max_minutes=0"), tmp_path / "bad")


def test_a_custom_actor_and_terrain_type_from_the_users_files_train_and_reload_without_code(tmp_path, monkeypatch):
    from parkour_torchrl.eval import training_env_kwargs
    from parkour_torchrl.modules import TeacherModel

    monkeypatch.chdir(ROOT)  # the specs are paths relative to the working directory, as on the command line
    overrides = ["model=custom", "model.network=examples/custom_actor.py:ResidualMLP",
                 "model.network_kwargs={width: 32, blocks: 1}", "imports=[examples/custom_terrain_type.py]",
                 "env.terrain.types=[descent,flat]", "env.terrain.weights=null", "env.terrain.num_cols=2",
                 "env.terrain.num_rows=1", *TINY]
    recipe.train(_cfg(*overrides), tmp_path)
    checkpoint = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert checkpoint["model_config"]["actor_spec"] == {"object": "examples/custom_actor.py:ResidualMLP",
                                                        "kwargs": {"width": 32, "blocks": 1}}
    model = TeacherModel.from_checkpoint(tmp_path / "checkpoints" / "last.pt")  # no actor=: rebuilt from the spec
    assert model.name == "ResidualMLP"
    assert type(model.actor.module if hasattr(model.actor, "module") else model.actor).__name__ != "MoEActor"
    for name, value in model.state_dict().items():
        assert torch.equal(value, checkpoint["model"][name]), name
    assert training_env_kwargs(checkpoint)["terrain"]["types"] == ["descent", "flat"]


def test_a_custom_model_without_a_network_is_one_line_naming_the_setting(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / "ppo_teacher.py"), "model=custom", *TINY,
                          f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 2
    assert out.stderr.strip() == ("ppo_teacher: error: model.network must be '<module or file.py>:<name>', "
                                  "got None")


# ------------------------------------------------------------------ issue 24: nothing lost, nothing silently wrong
def test_a_new_run_into_a_folder_that_holds_a_run_is_refused_and_the_run_kept(tmp_path, env_double):
    run = tmp_path / "run"
    recipe.train(_cfg("model=mlp_small", *TINY), run)
    with pytest.raises(ConfigError, match=r"holds a run \(checkpoints/last\.pt\): a new run needs a folder"):
        recipe.train(_cfg("model=moe", *TINY), run)
    assert load_checkpoint(run / "checkpoints" / "last.pt")["model_config"]["actor_name"] == "mlp_small"
    assert _csv_steps(run, "mlp_small") == [0, 1] and not (run / "csv" / "ppo_teacher_moe").exists()


def test_a_folder_another_run_is_writing_is_refused(tmp_path, env_double):
    import fcntl

    run = tmp_path / "run"
    run.mkdir()
    other = os.open(run / ".run.lock", os.O_RDWR | os.O_CREAT)  # another process's lock on the folder
    fcntl.flock(other, fcntl.LOCK_EX)
    try:
        with pytest.raises(ConfigError, match=r"is in use by another run"):
            recipe.train(_cfg("model=mlp_small", *TINY), run)
    finally:
        os.close(other)
    assert not (run / "checkpoints").exists()


def test_non_finite_training_stops_and_keeps_the_last_finite_checkpoint(tmp_path, env_double):
    from parkour_torchrl.errors import NonFiniteTrainingError

    real_update, calls = recipe.ppo_update, []

    def update_going_nan(batch, loss, *args, **kwargs):
        calls.append(1)
        metrics = real_update(batch, loss, *args, **kwargs)
        if len(calls) == 2:  # a NaN input in iteration 1: the step wrote NaN into the weights
            with torch.no_grad():
                for p in loss.parameters():
                    p.fill_(float("nan"))
            metrics["loss_total"] = float("nan")
        return metrics

    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setattr(recipe, "ppo_update", update_going_nan)
    try:
        with pytest.raises(NonFiniteTrainingError, match=r"iteration 1: train/loss_total is nan.*last\.pt keeps "
                                                         r"iteration 0"):
            recipe.train(_cfg("model=mlp_small", *TINY[:2], "algo.max_iterations=4", "logger=csv"), tmp_path)
    finally:
        monkeypatch.undo()
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["iteration"] == 0 and all(torch.isfinite(v).all() for v in ckpt["model"].values())
    assert _csv_steps(tmp_path, "mlp_small") == [0]
    assert (tmp_path / "learning_curves.png").is_file()


def test_a_resume_applies_a_learning_rate_the_command_line_changed(tmp_path, env_double, capsys):
    run = tmp_path / "run"
    recipe.train(_cfg("model=mlp_small", *TINY, "algo.lr=1e-3", "algo.adaptive_kl=false"), run)
    _resume(run, f"resume={run / 'checkpoints' / 'last.pt'}", "algo.max_iterations=3", "algo.lr=1e-4")
    groups = load_checkpoint(run / "checkpoints" / "last.pt")["optimizers"]["ppo"]["param_groups"]
    assert [g["lr"] for g in groups] == [1e-4] * len(groups)
    assert "algo.lr=0.0001 (the checkpoint was trained with 0.001)" in capsys.readouterr().out


def test_final_lr_anneals_the_lr_on_a_line_and_a_resume_continues_it(tmp_path, env_double):
    run = tmp_path / "run"
    anneal = ("algo.lr=1e-3", "algo.final_lr=1e-4", "algo.adaptive_kl=false")
    recipe.train(_cfg("model=mlp_small", *TINY, *anneal, "algo.max_iterations=4"), run)
    lrs = [row[1] for row in _csv_rows(run, "mlp_small", "train/lr")]
    assert lrs == pytest.approx([1e-3, 7e-4, 4e-4, 1e-4])
    # the line is a function of the iteration and max_iterations alone: a run resumed
    # with a longer budget follows the longer run's line from where it stopped
    run_b = tmp_path / "b"
    recipe.train(_cfg("model=mlp_small", *TINY, *anneal), run_b)
    _resume(run_b, f"resume={run_b / 'checkpoints' / 'last.pt'}", *anneal, "algo.max_iterations=4")
    assert [row[1] for row in _csv_rows(run_b, "mlp_small", "train/lr")][2:] == pytest.approx(lrs[2:])


def test_final_lr_with_the_adaptive_kl_lr_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"^algo\.final_lr anneals a fixed lr.*got final_lr 1e-05"):
        recipe.train(_cfg("model=moe", *TINY[:1], "algo.adaptive_kl=true", "algo.final_lr=1e-5"), tmp_path)


def test_an_interrupt_before_the_save_reports_the_iteration_last_pt_holds(tmp_path, env_double, monkeypatch, capsys):
    monkeypatch.setattr(recipe, "save_on_main_rank", interrupted_on_call(recipe.save_on_main_rank))
    result = recipe.train(_cfg("model=mlp_small", *TINY[:2], "algo.max_iterations=5", "logger=csv"), tmp_path)
    assert result["stopped"] == "interrupted"
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["iteration"] == 0
    assert "interrupted: last.pt holds iteration 0;" in capsys.readouterr().out


def test_sigterm_stops_a_run_as_ctrl_c_does(tmp_path, env_double, monkeypatch):
    import signal

    from parkour_torchrl.utils.signals import interrupted_exit_status, stop_on_signals

    real_update, calls = recipe.ppo_update, []

    def update_then_preempted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return real_update(*args, **kwargs)

    monkeypatch.setattr(recipe, "ppo_update", update_then_preempted)
    with stop_on_signals():  # as run_recipe runs a recipe
        result = recipe.train(_cfg("model=mlp_small", *TINY[:2], "algo.max_iterations=5", "logger=csv"), tmp_path)
        assert interrupted_exit_status() == 143
    assert result["stopped"] == "interrupted"
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["iteration"] in (0, 1)
    assert (tmp_path / "learning_curves.png").is_file() and not list((tmp_path / "checkpoints").glob(".*.tmp"))


def test_a_resume_that_cannot_continue_is_one_line_naming_the_setting(tmp_path, env_double):
    from parkour_torchrl.errors import CheckpointError
    from parkour_torchrl.utils import save_checkpoint, weights_only

    run = tmp_path / "run"
    recipe.train(_cfg("model=mlp_small", *TINY), run)
    last = run / "checkpoints" / "last.pt"
    with pytest.raises(ConfigError, match=r"was trained with noise=True, not noise=False: a resumed run keeps it"):
        _resume(run, f"resume={last}", "algo.max_iterations=3", "noise=false")
    copy = save_checkpoint(weights_only(load_checkpoint(last)), tmp_path / "teacher.pt")
    with pytest.raises(CheckpointError, match=r"is a weights-only copy \(scripts/weights_only\.py\)"):
        _resume(tmp_path / "branch", f"resume={copy}", "algo.max_iterations=3")
    student = load_checkpoint(last)
    student["model_config"]["kind"] = "student"
    student = save_checkpoint(student, tmp_path / "student" / "checkpoints" / "last.pt")
    with pytest.raises(CheckpointError, match=r"is a student checkpoint; recipes/ppo_teacher\.py continues teacher "
                                              r"runs \(resume it with recipes/student\.py\)"):
        _resume(tmp_path / "branch", f"resume={student}", "algo.max_iterations=3")
    assert _csv_steps(run, "mlp_small") == [0, 1] and not (tmp_path / "branch").exists()


def test_the_command_line_refuses_a_run_folder_and_a_resume_before_writing_anything(tmp_path):
    from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint, weights_only

    net = torch.nn.Linear(2, 2)
    net.config = {"actor_name": "mlp_small", "actor_kwargs": {}}
    run = tmp_path / "old_run"
    save_checkpoint(make_training_checkpoint(iteration=0, model=net, optimizers={}), run / "checkpoints" / "last.pt")
    (run / ".hydra").mkdir()
    (run / ".hydra" / "config.yaml").write_text("the old run's record\n")
    out = _run_recipe("model=mlp_small", f"hydra.run.dir={run}", cwd=tmp_path)
    assert out.returncode == 2, out.stderr[-2000:]
    assert out.stderr.strip() == (f"ppo_teacher: error: {run} holds a run (checkpoints/last.pt): a new run needs a "
                                  "folder of its own (leave hydra.run.dir at its default, or name a new folder); to "
                                  "continue that run, resume=<its checkpoints/last.pt>")
    assert (run / ".hydra" / "config.yaml").read_text() == "the old run's record\n"
    copy = save_checkpoint(weights_only(load_checkpoint(run / "checkpoints" / "last.pt")), tmp_path / "teacher.pt")
    out = _run_recipe(f"resume={copy}", cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "is a weights-only copy" in out.stderr
    assert not list((tmp_path / "outputs").glob("ppo_teacher/*/*"))  # no empty run folder left


@pytest.mark.slow
def test_sigterm_from_the_command_line_stops_cleanly_with_exit_status_143(tmp_path):
    import signal
    import time

    run = tmp_path / "run"
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    proc = subprocess.Popen([sys.executable, str(ROOT / "recipes" / "ppo_teacher.py"), "model=mlp_small", *TINY[:2],
                             "algo.max_iterations=500", "logger=csv", f"hydra.run.dir={run}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    deadline = time.time() + 240
    while not (run / "checkpoints" / "last.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert "interrupted: last.pt holds iteration" in out and "Traceback" not in err
    assert (run / "learning_curves.png").is_file() and not list((run / "checkpoints").glob(".*.tmp"))
