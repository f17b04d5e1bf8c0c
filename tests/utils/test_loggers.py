import pytest

from parkour_torchrl.eval import read_scalars
from parkour_torchrl.utils import close_loggers, csv_scalars_dir, keep_scalars_through, log_metrics, make_loggers


def test_csv_logger_writes_one_file_per_metric(tmp_path):
    loggers = make_loggers("csv", tmp_path, exp_name="run")
    for step in range(3):
        log_metrics(loggers, {"train/loss_objective": float(step), "episode/return": 2.0 * step}, step=step)
    close_loggers(loggers)
    scalars = read_scalars(csv_scalars_dir(tmp_path, "run"))
    assert scalars["train/loss_objective"][:, 1].tolist() == [0.0, 1.0, 2.0]
    assert scalars["episode/return"][:, 0].tolist() == [0.0, 1.0, 2.0]


def test_wandb_offline_writes_a_local_run_and_the_csv(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    loggers = make_loggers("wandb", tmp_path, exp_name="run", wandb_mode="offline", config={"seed": 0})
    assert [type(lg).__name__ for lg in loggers] == ["CSVLogger", "WandbLogger"]
    log_metrics(loggers, {"episode/return": 1.0}, step=0)
    close_loggers(loggers)
    assert list((tmp_path / "wandb").glob("offline-run-*"))
    assert (csv_scalars_dir(tmp_path, "run") / "episode" / "return.csv").read_text().strip() == "0,1.0"


@pytest.mark.parametrize("kind, mode, match", [("mlflow", "offline", "logger kind"), ("wandb", "cloud", "logger.mode")])
def test_bad_logger_settings_are_named(tmp_path, kind, mode, match):
    with pytest.raises(ValueError, match=match):
        make_loggers(kind, tmp_path, wandb_mode=mode)


def test_keep_scalars_through_trims_in_place_and_copies(tmp_path):
    src = tmp_path / "a" / "scalars"
    (src / "train").mkdir(parents=True)
    (src / "train" / "loss.csv").write_text("0,1.0\n1,0.5\n2,0.25\n3,0.1")  # a kill cut the last line short
    dst = tmp_path / "b" / "scalars"
    assert keep_scalars_through(src, 1, dst) == 2
    assert (dst / "train" / "loss.csv").read_text() == "0,1.0\n1,0.5\n"
    assert (src / "train" / "loss.csv").read_text().count("\n") == 3  # the source is left alone
    (src / "train" / "loss.csv").write_text("0,1.0\n1,0.5\n2,")
    assert keep_scalars_through(src, 5) == 1
    assert (src / "train" / "loss.csv").read_text() == "0,1.0\n1,0.5\n"


def test_tensorboard_writes_event_files_and_the_csv(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    loggers = make_loggers("tensorboard", tmp_path, exp_name="run",
                           config={"seed": 0, "algo": {"lr": 1e-3, "hidden": [1, 2]}, "note": None})
    assert [type(lg).__name__ for lg in loggers] == ["CSVLogger", "TensorboardLogger"]
    for step in range(3):
        log_metrics(loggers, {"episode/return": float(step)}, step=step)
    close_loggers(loggers)
    events = EventAccumulator(str(tmp_path / "tensorboard" / "run"))
    events.Reload()
    assert [e.value for e in events.Scalars("episode/return")] == [0.0, 1.0, 2.0]
    assert (csv_scalars_dir(tmp_path, "run") / "episode" / "return.csv").exists()


def test_both_recipes_accept_logger_tensorboard():
    from hydra import compose, initialize_config_dir
    from pathlib import Path

    from parkour_torchrl.configs import register_configs
    from parkour_torchrl.utils.recipe_config import LoggerConfig

    register_configs()
    conf = str(Path(__file__).resolve().parents[2] / "conf")
    with initialize_config_dir(config_dir=conf, version_base=None):
        cfg = compose(config_name="ppo_teacher", overrides=["logger=tensorboard"])
    assert cfg.logger.kind == "tensorboard"  # the group exists (conf/logger/tensorboard.yaml)
    assert LoggerConfig.from_config(cfg.logger).kind == "tensorboard"  # both recipes' logger section


def test_every_logger_comes_from_torchrls_get_logger(tmp_path, monkeypatch):
    import torchrl.record.loggers as torchrl_loggers

    from parkour_torchrl.utils import loggers as module

    built = []

    def recording(kind, *args, **kwargs):
        built.append(kind)
        return torchrl_loggers.get_logger(kind, *args, **kwargs)

    monkeypatch.setattr(module, "get_logger", recording)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    close_loggers(make_loggers("wandb", tmp_path / "w", exp_name="run", wandb_mode="disabled"))
    close_loggers(make_loggers("csv", tmp_path / "c", exp_name="run"))
    assert built == ["csv", "wandb", "csv"]
    # get_logger's CSV logger writes a logged video as an MP4 (CSVLogger's own default: a .pt tensor dump)
    assert make_loggers("csv", tmp_path / "v", exp_name="run")[0].video_format == "mp4"
