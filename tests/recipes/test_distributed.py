"""The recipes under torchrun: 2 CPU ranks (gloo) of a tiny teacher run, its resume, and a student run."""

import os
import subprocess
import sys

import pytest
import torch

from parkour_torchrl.utils import load_checkpoint
from tests.recipes.recipe_helpers import ROOT, train_tiny_teacher

#: 2 envs per rank x 8 steps, one epoch of 2 minibatches; the spread check every iteration.
TINY = ["model=mlp_small", "env.num_envs=2", "algo.steps_per_env=8", "algo.epochs=1", "algo.num_minibatches=2",
        "logger=csv", "seed=0", "distributed.verify_every=1"]


def _torchrun(recipe: str, *overrides: str, cwd, nproc: int = 2) -> subprocess.CompletedProcess:
    # PYTHONPATH: the ranks import this checkout's package, whatever is installed.
    env = dict(os.environ, HYDRA_FULL_ERROR="0", PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}",
                           str(ROOT / "recipes" / f"{recipe}.py"), *overrides],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def _csv(run, exp_name, name):
    path = run / "csv" / exp_name / "scalars" / f"{name}.csv"
    return [(int(step), float(value)) for step, value in (line.split(",") for line in path.read_text().split())]


@pytest.mark.slow  # 30 s-2.5 min on this loaded 2-core machine; tests/utils/test_distributed.py is the fast subset
def test_two_ranks_stay_identical_and_resume(tmp_path):
    run = tmp_path / "outputs" / "run"
    first = _torchrun("ppo_teacher", *TINY, "algo.max_iterations=3", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    assert _csv(run, "ppo_teacher_mlp_small", "dist/parameter_spread") == [(0, 0.0), (1, 0.0), (2, 0.0)]
    # both ranks' envs in the logged figures: 2 ranks x 2 envs x 8 steps per iteration
    assert _csv(run, "ppo_teacher_mlp_small", "time/env_steps") == [(0, 32.0), (1, 64.0), (2, 96.0)]
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["iteration"] == 2 and len(ckpt["ranks"]) == 2
    assert not torch.equal(ckpt["ranks"][0]["rng"]["torch_cpu"], ckpt["ranks"][1]["rng"]["torch_cpu"])  # own streams
    assert [p.name for p in (tmp_path / "outputs").iterdir()] == ["run"]  # rank 1 made no run folder

    resumed = _torchrun("ppo_teacher", f"resume={run}/checkpoints/last.pt", "algo.max_iterations=4", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert resumed.stdout.count(f"resuming in {run} after iteration 2") == 1  # rank 0 alone says it
    assert _csv(run, "ppo_teacher_mlp_small", "dist/parameter_spread") == [(i, 0.0) for i in range(4)]
    assert load_checkpoint(run / "checkpoints" / "last.pt")["iteration"] == 3

    # the 2-rank checkpoint refuses one process, naming both counts
    alone = subprocess.run([sys.executable, str(ROOT / "recipes" / "ppo_teacher.py"),
                            f"resume={run}/checkpoints/last.pt", "algo.max_iterations=5"],
                           capture_output=True, text=True, cwd=tmp_path, timeout=300,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert alone.returncode == 2
    assert "was written by 2 ranks but this job has 1 process" in alone.stderr


@pytest.mark.slow
def test_student_on_two_ranks(tmp_path):
    teacher = train_tiny_teacher(tmp_path / "teacher")
    run = tmp_path / "student"
    out = _torchrun("student", f"teacher={teacher}", "env.num_envs=2", "algo.steps_per_env=4",
                    "algo.max_iterations=2", "logger=csv", "distributed.verify_every=1", f"hydra.run.dir={run}",
                    cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert _csv(run, "student", "dist/parameter_spread") == [(0, 0.0), (1, 0.0)]
    assert len(load_checkpoint(run / "checkpoints" / "last.pt")["ranks"]) == 2
