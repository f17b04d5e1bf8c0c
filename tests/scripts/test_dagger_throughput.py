"""scripts/dagger_throughput.py: the camera env's steps/s and the whole student iteration's, from one run."""

import re

import pytest

from tests.recipes.recipe_helpers import load_script

script = load_script("dagger_throughput")


@pytest.mark.slow
def test_prints_the_camera_env_and_the_whole_iteration_and_their_ratio(capsys):
    assert script.main(["--iterations", "1", "--warmup", "1", "env.num_envs=2", "algo.steps_per_env=5",
                        "student.hidden_size=16"]) == 0
    out = capsys.readouterr().out
    env = float(re.search(r"camera env\s+env steps/s: min \S+ median (\S+)", out).group(1).replace(",", ""))
    whole = float(re.search(r"iteration\s+env steps/s: min \S+ median (\S+)", out).group(1).replace(",", ""))
    ratio = float(re.search(r"ratio iteration / camera env: (\S+)", out).group(1))
    assert env > 0 and whole > 0 and ratio == pytest.approx(whole / env, rel=0.3, abs=0.05)  # of the printed, rounded medians
    assert "2 envs x 5 steps = 10 frames" in out


def test_iterations_and_warmup_must_be_positive(capsys):
    with pytest.raises(SystemExit) as exit_info:
        script.main(["--iterations", "0"])
    assert exit_info.value.code == 2 and "must be >= 1" in capsys.readouterr().err
