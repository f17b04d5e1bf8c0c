from parkour_torchrl.envs import benchmark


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
