"""mujoco_warp's buffers, overflow bits and CUDA-graph policy, on Warp's CPU kernels.

An overflow of the contact array that every world shares is not a divergence of any
world (mujoco-warp flags all of them at once): it raises, naming ``nconmax``. A world's
own constraint rows overflowing is that world's failure, with a warning naming
``njmax``. The soft bits (EPA horizon, CCD, height field, solver iterations) fail
nothing. The first mujoco_warp backend of a process loads Warp's kernels (compiled
once, then cached on disk).
"""

from __future__ import annotations

import gc
import logging
import warnings

import pytest
import torch

pytest.importorskip("mujoco_warp")

from parkour_torchrl.envs import ParkourEnv  # noqa: E402
from parkour_torchrl.sim.backends import make_backend  # noqa: E402
from parkour_torchrl.sim.backends.mujoco_warp import (  # noqa: E402
    DEFAULT_NCONMAX,
    DEFAULT_NJMAX,
    ContactOverflowError,
    GraphRunner,
    normalize_device,
)
from parkour_torchrl.envs.parkour_env import PER_ENV_FIELDS, compose_model  # noqa: E402
from parkour_torchrl.errors import ConfigError  # noqa: E402
from parkour_torchrl.terrain import TerrainConfig, TerrainGrid  # noqa: E402

EPA_HORIZON, CCD, HFIELD, ITERATIONS = 1 << 8, 1 << 4, 1 << 5, 1 << 9
NEFC, BROADPHASE = 1 << 0, 1 << 2


@pytest.fixture(scope="module")
def model():
    return compose_model(TerrainGrid(TerrainConfig(num_rows=1, num_cols=2), seed=0))


def _sim(model, **options):
    sim = make_backend("mujoco_warp", model, 3, per_env_fields=PER_ENV_FIELDS, device="cpu", **options)
    sim.forward(torch.arange(3))
    return sim


def _with_bits(sim, bits):
    """Make the next step's substeps leave ``bits`` (one int per world) in mujoco-warp's overflow array."""
    sim._substeps = lambda nstep: sim._overflow.copy_(torch.as_tensor(bits, dtype=sim._overflow.dtype))


def test_defaults_are_sized_for_a_fallen_robot_and_the_env_passes_its_settings(model):
    sim = _sim(model)
    assert (sim.nconmax, sim.njmax) == (DEFAULT_NCONMAX, DEFAULT_NJMAX) == (64, 192)
    assert sim._d.njmax == 192 and sim._d.naconmax == 3 * 64
    env = ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, backend="mujoco_warp", seed=0,
                     nconmax=96, njmax=128)
    assert (env.sim.nconmax, env.sim.njmax) == (96, 128)
    assert ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, nconmax=96).backend \
        == "mujoco_batch"  # which grows its own buffers
    with pytest.raises(ConfigError, match="^nconmax must be"):
        ParkourEnv(num_envs=2, nconmax=0)


def test_soft_overflow_bits_fail_no_world(model):
    sim = _sim(model)
    _with_bits(sim, [EPA_HORIZON, CCD | HFIELD, ITERATIONS])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert sim.step(1).tolist() == [False, False, False]


def test_a_world_over_njmax_is_that_world_failing_with_a_warning_naming_njmax(model):
    sim = _sim(model)
    _with_bits(sim, [0, NEFC, EPA_HORIZON])
    with pytest.warns(RuntimeWarning, match=r"1 world\(s\) had more than njmax=192 .* raise the env's njmax"):
        assert sim.step(1).tolist() == [False, True, False]
    assert sim.overflows == {"contact_array": 0, "constraint_rows": 1}


def test_an_overflow_of_the_shared_contact_array_raises_naming_nconmax_not_a_mass_reset(model):
    sim = _sim(model)
    _with_bits(sim, [BROADPHASE] * 3)
    with pytest.raises(ContactOverflowError, match=r"all 3 worlds overflowed .* raise the env's nconmax setting "
                                                   r"\(e.g. nconmax=128\)"):
        sim.step(1)
    warn = _sim(model, on_overflow="warn")
    _with_bits(warn, [BROADPHASE] * 3)
    with pytest.warns(RuntimeWarning, match="nconmax=64"):
        assert not warn.step(1).any()
    assert warn.overflows["contact_array"] == 1


def test_a_real_overflow_of_small_buffers_is_caught_and_no_world_prints(model, capfd):
    # a standing Go2's four feet touch the ground: 4 contacts x 3 rows (elliptic cones) > 4 rows
    sim = _sim(model, njmax=4, on_overflow="warn")
    with pytest.warns(RuntimeWarning, match="njmax=4"):
        failed = sim.step(2)
    assert failed.all()
    assert "overflow" not in capfd.readouterr().out  # warp's printf per world is off
    with pytest.raises(ContactOverflowError, match="nconmax=1 "):
        _sim(model, nconmax=1).step(2)


def test_the_backend_holds_cuda_with_its_index(monkeypatch):
    monkeypatch.setattr(torch.cuda, "current_device", lambda: 0)
    assert normalize_device("cuda") == torch.device("cuda:0") == normalize_device(torch.device("cuda", 0))
    assert normalize_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="'cpu' or 'cuda"):
        normalize_device("meta")


def test_the_graph_runner_warms_captures_without_the_collector_then_replays():
    log = []

    def capture(fn):
        log.append(("capture", gc.isenabled()))
        return "graph"

    runner = GraphRunner(True, capture=capture, replay=log.append)
    for _ in range(3):
        runner("step", lambda: log.append("eager"))
    assert log == ["eager", ("capture", False), "graph", "graph"] and gc.isenabled()
    off = GraphRunner(False, capture=capture, replay=log.append)
    log.clear()
    off("step", lambda: log.append("eager"))
    off("step", lambda: log.append("eager"))
    assert log == ["eager", "eager"]


def test_a_failed_capture_falls_back_to_eager_with_one_logged_line(caplog):
    calls = []

    def capture_but_set_const(fn):
        if fn is set_const:
            raise RuntimeError("operation not permitted when stream is capturing")
        return "graph"

    def set_const():
        calls.append("eager set_const")

    runner = GraphRunner(True, capture=capture_but_set_const, replay=calls.append)
    with caplog.at_level(logging.WARNING, logger="parkour_torchrl.sim.backends.mujoco_warp"):
        for _ in range(4):
            runner("set_const", set_const)
            runner("step", lambda: calls.append("eager step"))
    assert calls == ["eager set_const", "eager step"] + ["eager set_const", "graph"] * 3 and gc.isenabled()
    assert runner.eager == {"set_const"}  # the step keeps its graph
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "capture of 'set_const' failed (RuntimeError" in lines[0] and "eagerly" in lines[0]
