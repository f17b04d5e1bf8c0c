"""Why the library keeps its own checkpoint writer, signal handling and resume merge instead of torchrl.checkpoint's.

Each test shows, on the installed TorchRL, the behaviour that the library's counterpart
does not have (and that its own tests pin); the docstrings of ``utils/checkpoint.py``,
``utils/signals.py`` and ``utils/resume.resume_config`` cite them. A TorchRL release that
changes one of these fails its test here: the reason to revisit the choice.
"""

import os
import signal

import pytest
import torch
from omegaconf import OmegaConf
from tests.utils.signal_helpers import spin_until_handled as _spin
from torchrl.checkpoint import Checkpoint, StopOnSignal, resolve_checkpoint_path, resume_config

from parkour_torchrl.errors import CheckpointError
from parkour_torchrl.utils import load_checkpoint, save_checkpoint
from parkour_torchrl.utils.signals import stop_on_signals


def _interrupt_second_replace(monkeypatch):
    calls = []
    replace = os.replace

    def second_interrupted(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C between two renames
        return replace(src, dst)

    monkeypatch.setattr(os, "replace", second_interrupted)
    return calls


def test_an_interrupted_torchrl_checkpoint_save_loses_the_previous_checkpoint(tmp_path, monkeypatch):
    net = torch.nn.Linear(2, 2)
    Checkpoint(policy=net).save(tmp_path / "last")
    _interrupt_second_replace(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        Checkpoint(policy=net).save(tmp_path / "last")
    # the old one was moved aside, the new one never moved in, and the backup was removed
    assert not (tmp_path / "last").exists() and not list(tmp_path.iterdir())


def test_the_librarys_save_is_one_rename_and_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = save_checkpoint({"iteration": 1}, tmp_path / "last.pt")
    calls = _interrupt_second_replace(monkeypatch)
    save_checkpoint({"iteration": 2}, path)  # one os.replace: the second one never comes
    assert len(calls) == 1 and load_checkpoint(path)["iteration"] == 2


def test_torchrl_checkpoint_save_does_not_fsync_and_the_librarys_does(tmp_path, monkeypatch):
    synced = []
    fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), fsync(fd))[1])
    Checkpoint(policy=torch.nn.Linear(2, 2)).save(tmp_path / "torchrl")
    assert synced == []  # a power cut after the rename can leave empty payload files
    save_checkpoint({"w": torch.ones(2)}, tmp_path / "last.pt")
    assert len(synced) == 1


def test_a_corrupt_tensor_loads_silently_from_a_torchrl_checkpoint(tmp_path):
    net = torch.nn.Linear(4, 4)
    path = Checkpoint(policy=net).save(tmp_path / "ck")
    weight = next(p for p in path.rglob("*.memmap") if p.stat().st_size == net.weight.numel() * 4)
    data = bytearray(weight.read_bytes())
    data[5] ^= 0xFF
    weight.write_bytes(bytes(data))
    other = torch.nn.Linear(4, 4)
    assert Checkpoint(policy=other).load(path).loaded == {"policy"}  # no error
    assert not torch.equal(other.weight, net.weight)
    # the library's checkpoints carry a CRC-32 per tensor and refuse such a file
    saved = save_checkpoint({"model": net.state_dict()}, tmp_path / "last.pt")
    raw = bytearray(saved.read_bytes())
    at = raw.find(net.weight.detach().numpy().tobytes())
    raw[at + 5] ^= 0xFF
    saved.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="fails its checksum"):
        load_checkpoint(saved)


def test_torchrls_resume_reads_no_existing_checkpoint_and_drops_a_group_choice(tmp_path):
    last = save_checkpoint({"iteration": 0, "config": {"seed": 0}}, tmp_path / "run" / "checkpoints" / "last.pt")
    with pytest.raises(FileNotFoundError):
        resolve_checkpoint_path(last)  # every recipes' checkpoint (last.pt, iter_<n>.pt, pretrained/) is a torch.save file
    with pytest.raises(Exception, match="manifest"):
        resume_config(OmegaConf.create({}), last, overrides=[])
    saved = Checkpoint(config={"model": {"name": "moe", "num_experts": 16}, "seed": 0}).save(tmp_path / "ck")
    resumed = resume_config(OmegaConf.create({}), saved, overrides=["model=mlp_small"])
    assert resumed.model == "mlp_small"  # the group's whole config replaced by its option's name


def test_stop_on_signal_interrupts_the_wind_down_at_the_second_signal_and_the_librarys_does_not(capsys, ctrl_c_raises):
    with StopOnSignal() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        _spin()
        assert stop.requested  # a flag the loop must poll
        with pytest.raises(KeyboardInterrupt):  # torchrun's SIGTERM after a Ctrl-C: the checkpoint/plot is cut short
            os.kill(os.getpid(), signal.SIGTERM)
            _spin()
    wound_down = False
    with stop_on_signals():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            _spin()
        except KeyboardInterrupt:
            os.kill(os.getpid(), signal.SIGTERM)  # ignored, with a note on stderr
            _spin()
            wound_down = True
    assert wound_down and "SIGTERM while stopping: ignored" in capsys.readouterr().err
