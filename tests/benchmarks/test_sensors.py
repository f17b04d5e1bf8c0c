from parkour_torchrl.benchmarks import sensors as benchmark


def test_benchmark_reports_camera_and_bound_rates(capsys):
    rows = benchmark.main(["--num-envs", "2", "--repeats", "1", "--threads", "1", "--rows", "2", "--cols", "6",
                           "--env-steps", "5"])
    assert [r["num_envs"] for r in rows] == [2]
    row = rows[0]
    assert row["camera_images_per_s"] > 0 and row["bound_images_per_s"] > 0
    assert (row["height"], row["width"]) == (120, 160)
    assert "bound images/s" in capsys.readouterr().out
    assert row["env_steps_per_s_camera_on"] > 0 and row["env_steps_per_s_camera_off"] > 0
