import os

import pytest
import torch

from parkour_torchrl.errors import CheckpointError
from parkour_torchrl.utils import (
    check_model_matches,
    load_checkpoint,
    make_training_checkpoint,
    restore_random_state,
    restore_training_checkpoint,
    save_checkpoint,
)
from parkour_torchrl.utils.checkpoint import checkpoint_for_rank, rank_state, rng_state, set_rng_state


class _Net(torch.nn.Module):
    def __init__(self, name="moe", width=4):
        super().__init__()
        self.lin = torch.nn.Linear(3, width)
        self.config = {"actor_name": name, "actor_kwargs": {"width": width}}


class _Curriculum:
    def __init__(self):
        self.levels = torch.tensor([0, 1, 2])

    def curriculum_state_dict(self):
        return {"levels": self.levels.clone()}

    def load_curriculum_state_dict(self, state):
        self.levels = state["levels"].clone()


def test_save_is_atomic_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint({"iteration": 1}, path)
    save_checkpoint({"iteration": 2}, path)
    assert load_checkpoint(path)["iteration"] == 2
    assert os.listdir(path.parent) == ["last.pt"]


def test_failed_save_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint({"iteration": 1}, path)
    with pytest.raises(Exception):
        save_checkpoint({"iteration": 2, "bad": lambda: None}, path)  # lambdas do not pickle
    assert load_checkpoint(path)["iteration"] == 1
    assert os.listdir(tmp_path) == ["last.pt"]


def test_load_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_checkpoint(tmp_path / "nope.pt")


def test_training_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    net, env = _Net(), _Curriculum()
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    net.lin(torch.randn(5, 3)).sum().backward()
    opt.step()
    opt.param_groups[0]["lr"] = 1.23e-4  # e.g. adapted by the KL rule
    env.levels = torch.tensor([4, 5, 6])
    ckpt = make_training_checkpoint(iteration=7, model=net, optimizers={"ppo": opt}, config={"seed": 0}, env=env)
    save_checkpoint(ckpt, tmp_path / "last.pt")
    expected_next = torch.rand(3)

    torch.manual_seed(123)
    net2, env2 = _Net(), _Curriculum()
    opt2 = torch.optim.Adam(net2.parameters(), lr=3e-4)
    loaded = load_checkpoint(tmp_path / "last.pt")
    assert restore_training_checkpoint(loaded, model=net2, optimizers={"ppo": opt2}, env=env2) == 8
    restore_random_state(loaded, env2)
    for a, b in zip(net.state_dict().values(), net2.state_dict().values()):
        assert torch.equal(a, b)
    assert opt2.param_groups[0]["lr"] == 1.23e-4
    assert torch.equal(opt2.state_dict()["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])
    assert env2.levels.tolist() == [4, 5, 6]
    assert torch.equal(torch.rand(3), expected_next)
    assert loaded["config"] == {"seed": 0}
    assert loaded["model_config"] == net.config


def test_loading_into_another_model_names_both():
    ckpt = make_training_checkpoint(iteration=0, model=_Net("moe"), optimizers={})
    with pytest.raises(ValueError, match="'moe'.*'mlp_large'"):
        restore_training_checkpoint(ckpt, model=_Net("mlp_large"), optimizers={})
    with pytest.raises(ValueError, match="width"):  # same name, other kwargs
        restore_training_checkpoint(ckpt, model=_Net("moe", width=5), optimizers={})


def test_check_model_matches_accepts_equal_configs():
    cfg = {"actor_name": "moe", "actor_kwargs": {"top_k": 4}}
    check_model_matches(cfg, dict(cfg))


def test_rng_state_is_torchrls_global_rng_state_and_older_checkpoints_restore():
    import random

    import numpy as np
    from torchrl.checkpoint import GlobalRNGState

    state = rng_state()
    assert set(GlobalRNGState().state_dict()) == set(state) >= {"python", "numpy", "torch_cpu"}
    a = torch.rand(2)
    GlobalRNGState().load_state_dict(state)  # the same format both ways
    assert torch.equal(torch.rand(2), a)
    # a checkpoint written before (the library's own keys) resumes the same streams
    legacy = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    a = (torch.rand(2), np.random.rand(), random.random())
    set_rng_state(legacy)
    b = (torch.rand(2), np.random.rand(), random.random())
    assert torch.equal(a[0], b[0]) and a[1:] == b[1:]


@pytest.mark.skipif(torch.cuda.is_available(), reason="the machine has CUDA: its state restores")
def test_a_gpu_runs_random_state_resumes_on_a_cpu():
    from torchrl.checkpoint import GlobalRNGState

    state = {**rng_state(), "torch_cuda": [torch.zeros(16, dtype=torch.uint8)]}
    with pytest.raises(RuntimeError, match="CUDA is unavailable"):  # why set_rng_state filters it out
        GlobalRNGState().load_state_dict(state)
    a = torch.rand(2)
    set_rng_state(state)
    assert torch.equal(torch.rand(2), a)


def test_rng_state_round_trip():
    import random

    import numpy as np

    state = rng_state()
    a = (torch.rand(2), np.random.rand(), random.random())
    set_rng_state(state)
    b = (torch.rand(2), np.random.rand(), random.random())
    assert torch.equal(a[0], b[0]) and a[1:] == b[1:]


def test_next_save_removes_what_a_killed_save_left(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint({"iteration": 1}, path)
    (tmp_path / ".last.pt.k1ll3d.tmp").write_bytes(b"half a checkpoint")  # SIGKILL mid-write
    (tmp_path / ".iter_000050.pt.other.tmp").write_bytes(b"")  # another file's: not ours to remove
    save_checkpoint({"iteration": 2}, path)
    assert sorted(os.listdir(tmp_path)) == [".iter_000050.pt.other.tmp", "last.pt"]


def test_checkpoint_mode_follows_the_umask(tmp_path):
    previous = os.umask(0o022)
    try:
        path = save_checkpoint({"iteration": 1}, tmp_path / "last.pt")
    finally:
        os.umask(previous)
    assert oct(path.stat().st_mode & 0o777) == oct(0o644)


@pytest.mark.parametrize("content", [b"", b"not a checkpoint at all", "truncated"])
def test_unreadable_checkpoint_is_named_in_one_line(tmp_path, content):
    path = tmp_path / "last.pt"
    if content == "truncated":
        save_checkpoint({"iteration": 1, "w": torch.ones(1000)}, path)
        content = path.read_bytes()[:2000]
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=rf"^checkpoint {path} cannot be read \(\d+ bytes; truncated") as info:
        load_checkpoint(path)
    assert "\n" not in str(info.value)


def test_a_file_that_is_no_checkpoint_dict_is_named(tmp_path):
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="list.pt holds a list, not a checkpoint dict"):
        load_checkpoint(tmp_path / "list.pt")


def test_a_checkpoint_resumes_on_as_many_ranks_as_wrote_it():

    net = torch.nn.Linear(2, 2)
    net.config = {"actor_name": "linear", "actor_kwargs": {}}
    optimizers = {"main": torch.optim.Adam(net.parameters())}
    states = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        states.append(rank_state())
    ckpt = make_training_checkpoint(iteration=1, model=net, optimizers=optimizers, ranks=states)
    for rank in (0, 1):
        assert torch.equal(checkpoint_for_rank(ckpt, rank, 2)["rng"]["torch_cpu"], states[rank]["rng"]["torch_cpu"])
    with pytest.raises(CheckpointError, match="written by 2 ranks but this job has 1 process"):
        checkpoint_for_rank(ckpt, 0, 1)
    single = make_training_checkpoint(iteration=1, model=net, optimizers=optimizers)
    assert "ranks" not in single and checkpoint_for_rank(single, 0, 1)["rng"] is single["rng"]


# ------------------------------------------------------------------ issue 24: nothing lost, nothing silently wrong
def _overwrite_inside_a_tensor(path, nbytes=16):
    """Overwrites ``nbytes`` in the middle of the first tensor record of a torch zip (stored uncompressed)."""
    import zipfile

    with zipfile.ZipFile(path) as archive:
        info = next(i for i in archive.infolist() if "/data/" in i.filename and i.file_size >= 4 * nbytes)
    with open(path, "r+b") as f:
        f.seek(info.header_offset + 26)
        name_len, extra_len = (int.from_bytes(f.read(2), "little") for _ in range(2))
        f.seek(info.header_offset + 30 + name_len + extra_len + info.file_size // 2)
        f.write(b"\x7f" * nbytes)


def test_a_checkpoint_with_bytes_overwritten_inside_a_tensor_is_refused(tmp_path):
    path = save_checkpoint({"iteration": 1, "model": {"w": torch.ones(1000)}}, tmp_path / "last.pt")
    _overwrite_inside_a_tensor(path)
    with pytest.raises(CheckpointError, match=r"is corrupt: tensor model/w fails its checksum"):
        load_checkpoint(path)


def test_an_interrupt_during_a_save_waits_until_the_file_is_written(tmp_path, monkeypatch, ctrl_c_raises):
    import signal

    import parkour_torchrl.utils.checkpoint as checkpoint_module

    real_save = torch.save

    def save_interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C as the save begins
        sum(range(10 ** 5))  # the interpreter runs a handler between bytecodes
        real_save(*args, **kwargs)

    monkeypatch.setattr(checkpoint_module.torch, "save", save_interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint({"iteration": 2, "w": torch.ones(3)}, tmp_path / "last.pt")
    assert load_checkpoint(tmp_path / "last.pt")["iteration"] == 2  # the save completed, then the interrupt
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_full_disk_is_one_line_that_says_so_and_keeps_the_previous_file(tmp_path, monkeypatch):
    import shutil

    import parkour_torchrl.utils.checkpoint as checkpoint_module
    from parkour_torchrl.errors import CheckpointWriteError

    save_checkpoint({"iteration": 1}, tmp_path / "last.pt")

    def no_space(*args, **kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . PytorchStreamWriter failed writing file "
                           "data/0: file write failed")

    monkeypatch.setattr(checkpoint_module.torch, "save", no_space)
    monkeypatch.setattr(checkpoint_module.shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(100, 100, 0))
    with pytest.raises(CheckpointWriteError, match=r"^cannot write checkpoint .*last\.pt: the disk is full"):
        save_checkpoint({"iteration": 2}, tmp_path / "last.pt")
    monkeypatch.undo()
    assert load_checkpoint(tmp_path / "last.pt")["iteration"] == 1 and not list(tmp_path.glob(".*.tmp"))


def test_a_save_leaves_the_temporary_of_another_live_process_alone(tmp_path):
    live = tmp_path / f".last.pt.{os.getppid()}-0123456789ab.tmp"  # another run writing here
    dead = tmp_path / ".last.pt.4194304999-0123456789ab.tmp"  # no such process: a crash's leftover
    for stale in (live, dead):
        stale.write_bytes(b"partial")
    save_checkpoint({"iteration": 0}, tmp_path / "last.pt")
    assert live.exists() and not dead.exists()


def test_a_students_weights_only_copy_keeps_its_teacher():
    from parkour_torchrl.utils import weights_only

    full = {"model": {"w": torch.ones(2, dtype=torch.float64)}, "model_config": {"kind": "student"},
            "extra": {"teacher_config": {"actor_name": "moe"}, "teacher_model": {"t": torch.ones(2)}}}
    copy = weights_only(full)
    assert copy["extra"]["teacher_config"] == {"actor_name": "moe"}
    assert torch.equal(copy["extra"]["teacher_model"]["t"], torch.ones(2))
