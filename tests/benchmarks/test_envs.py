from parkour_torchrl.benchmarks import envs as benchmark


def test_benchmark_reports_env_and_physics_rates(capsys):
    rows = benchmark.main(["--num-envs", "4", "--steps", "2", "--repeats", "1", "--threads", "1",
                           "--rows", "2", "--cols", "6"])
    assert [r["num_envs"] for r in rows] == [4]
    row = rows[0]
    assert row["env_steps_per_s"] > 0 and row["physics_steps_per_s"] > 0
    assert 0 < row["physics_share"] < 1
    assert "physics steps/s" in capsys.readouterr().out


def test_benchmark_runs_on_papers_rough_ground(monkeypatch):
    built = []
    real = benchmark.ParkourEnv

    def spy(**kwargs):
        env = real(**kwargs)
        built.append(env)
        return env

    monkeypatch.setattr(benchmark, "ParkourEnv", spy)
    rows = benchmark.main(["--num-envs", "4", "--steps", "2", "--repeats", "1", "--threads", "1",
                           "--rows", "2", "--cols", "6", "--roughness", "0.02", "0.06"])
    assert rows[0]["env_steps_per_s"] > 0
    assert built[0].mj_model.nhfield > 0  # rough tiles are height fields


def test_the_physics_clock_waits_for_the_device_before_it_reads(monkeypatch):
    # a CUDA step queues its kernels and returns: a clock that does not synchronise times the launch
    import time
    from types import SimpleNamespace

    import torch

    pending = []

    def step(nstep):  # returns at once, its work still "running" on the device
        pending.append(0.05)
        return torch.zeros(1, dtype=torch.bool)

    def synchronize(device):
        assert device == torch.device("cuda", 0)
        time.sleep(sum(pending))
        pending.clear()

    monkeypatch.setattr(benchmark, "synchronize", synchronize)
    env = SimpleNamespace(sim=SimpleNamespace(step=step, device=torch.device("cuda", 0)))
    clock = benchmark._PhysicsClock(env)
    env.sim.step(4)
    assert clock.seconds >= 0.05 and not pending


def test_the_benchmarks_make_their_tensors_on_the_env_device():
    from parkour_torchrl.benchmarks import sensors as camera_benchmark
    from tests.device_mixing import foreign_default_device

    files = [benchmark.__file__, camera_benchmark.__file__]
    with foreign_default_device(*files) as check:
        benchmark.main(["--num-envs", "2", "--steps", "1", "--repeats", "1", "--threads", "1", "--rows", "1",
                        "--cols", "2"])
        camera_benchmark.main(["--num-envs", "2", "--repeats", "1", "--threads", "1", "--rows", "1", "--cols", "2",
                               "--env-steps", "1"])
    assert check.moved == []
