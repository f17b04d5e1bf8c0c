from pathlib import Path

import pytest

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils import (
    load_checkpoint,
    save_iteration_checkpoint,
    stop_report,
    time_budget_left,
    time_budget_spent,
)


def test_save_iteration_checkpoint_refreshes_last_and_keeps_every_nth(tmp_path):
    for iteration in range(5):
        save_iteration_checkpoint({"iteration": iteration}, tmp_path, iteration, every=2)
    assert load_checkpoint(tmp_path / "last.pt")["iteration"] == 4
    assert sorted(p.name for p in tmp_path.glob("iter_*.pt")) == ["iter_000002.pt", "iter_000004.pt"]


def test_stop_report_names_the_command_that_continues_the_run():
    ckpt, run = Path("run/checkpoints"), Path("run")
    assert stop_report("student", "done", completed=3, this_run=3, checkpoint_dir=ckpt, run_dir=run) is None
    limit = stop_report("ppo_teacher", "time_limit", completed=7, this_run=2, checkpoint_dir=ckpt, run_dir=run,
                        max_minutes=0.5)
    assert limit == ("algo.max_minutes=0.5 reached after iteration 6 (2 this run); "
                     "continue with: python recipes/ppo_teacher.py resume=run/checkpoints/last.pt")
    assert stop_report("student", "interrupted", completed=0, this_run=0, checkpoint_dir=ckpt,
                       run_dir=run).startswith("interrupted: no iteration completed")
    assert "last.pt holds iteration 2" in stop_report("student", "interrupted", completed=3, this_run=1,
                                                      checkpoint_dir=ckpt, run_dir=run)
    assert ("continue with: torchrun <the same launch options: 2 ranks> recipes/student.py resume="
            "run/checkpoints/last.pt") in stop_report("student", "interrupted", completed=3, this_run=1,
                                                      checkpoint_dir=ckpt, run_dir=run, world_size=2)


def test_time_budget_spent():
    assert not time_budget_spent(0.0, None)
    assert time_budget_spent(0.0, 1e-9)


def test_the_bar_says_how_much_of_the_time_budget_is_left():
    import time

    assert time_budget_left(time.perf_counter() - 90, 2) == {"left": "0.5 min"}
    assert time_budget_left(time.perf_counter() - 600, 2) == {"left": "0.0 min"}  # over: never negative
    assert time_budget_left(0.0, None) == {}


def test_ranks_other_than_0_get_no_run_folder_of_their_own():
    from parkour_torchrl.utils.recipe_main import hydra_overrides_for_rank

    assert hydra_overrides_for_rank({}) == [] and hydra_overrides_for_rank({"RANK": "0", "WORLD_SIZE": "4"}) == []
    overrides = hydra_overrides_for_rank({"RANK": "3", "WORLD_SIZE": "4"})
    assert "hydra.output_subdir=null" in overrides
    scratch = Path(next(o for o in overrides if o.startswith("hydra.run.dir=")).partition("=")[2])
    assert scratch.is_dir() and "rank3" in scratch.name


def test_a_failed_collective_is_one_line_and_exit_status_1(capsys, monkeypatch):
    import pytest
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from parkour_torchrl.utils.distributed import DistributedError
    from parkour_torchrl.utils.recipe_main import run_recipe

    def train(cfg, run_dir):
        raise DistributedError("rank 1 of 2: all-reduce of the gradients failed (Connection closed by peer)")

    fake = OmegaConf.create({"overrides": {"task": []}, "runtime": {"choices": {}, "output_dir": "."}})
    monkeypatch.setattr(HydraConfig, "get", staticmethod(lambda: fake))
    with pytest.raises(SystemExit) as exit_info:
        run_recipe("ppo_teacher", train, OmegaConf.create({"resume": None}))
    assert exit_info.value.code == 1
    assert capsys.readouterr().err == ("ppo_teacher: error: rank 1 of 2: all-reduce of the gradients failed "
                                       "(Connection closed by peer)\n")


def test_the_student_falls_back_to_the_committed_reference_teacher_only_when_no_run_wrote_one(tmp_path):
    from parkour_torchrl.utils.resume import REFERENCE_TEACHER, newest_teacher_checkpoint

    reference = tmp_path / REFERENCE_TEACHER
    reference.parent.mkdir(parents=True)
    reference.write_bytes(b"weights")
    assert newest_teacher_checkpoint(tmp_path) == reference
    trained = tmp_path / "outputs" / "ppo_teacher" / "moe" / "run" / "checkpoints" / "last.pt"
    trained.parent.mkdir(parents=True)
    trained.write_bytes(b"weights")
    assert newest_teacher_checkpoint(tmp_path) == trained  # a teacher the user trained comes first
    trained.unlink()
    with pytest.raises(ConfigError, match="teacher is not set"):
        newest_teacher_checkpoint(tmp_path, reference=None)


# ------------------------------------------------------------------ issue 24: nothing lost, nothing silently wrong
def test_non_finite_weights_are_never_saved_over_good_ones(tmp_path):
    import pytest
    import torch

    from parkour_torchrl.errors import NonFiniteTrainingError

    save_iteration_checkpoint({"iteration": 0, "model": {"w": torch.ones(2)}}, tmp_path, 0, every=50)
    with pytest.raises(NonFiniteTrainingError, match="weight w is NaN or infinite, not saved"):
        save_iteration_checkpoint({"iteration": 1, "model": {"w": torch.tensor([1.0, float("nan")])}}, tmp_path, 1,
                                  every=50)
    assert load_checkpoint(tmp_path / "last.pt")["iteration"] == 0


def test_a_new_run_gets_a_folder_no_other_launch_has(tmp_path):
    from omegaconf import OmegaConf

    from parkour_torchrl.utils import register_resolvers
    from parkour_torchrl.utils import run_folder

    register_resolvers()
    taken = tmp_path / "2026-12-23_21-00-00"
    taken.mkdir()  # a launch in the same second took it
    cfg = OmegaConf.create({"resume": None, "dir": f"${{resume_run_dir:${{resume}},{taken}}}"})
    assert cfg.dir == f"{taken}_2"
    run_folder._DEFAULTS.clear()  # a third launch
    assert OmegaConf.create({"resume": None, "dir": f"${{resume_run_dir:${{resume}},{taken}}}"}).dir == f"{taken}_3"


def test_a_folder_that_cannot_be_made_is_one_line(tmp_path):
    import pytest

    from parkour_torchrl.errors import ConfigError
    from parkour_torchrl.utils.run_folder import claim_run_dir

    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match=r"run folder .*file/run cannot be written"):
        claim_run_dir(tmp_path / "file" / "run")
