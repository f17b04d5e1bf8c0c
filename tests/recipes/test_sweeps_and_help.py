"""The recipes from the command line as Hydra apps: a multirun past a bad point, and --help."""

import os
import subprocess
import sys

from tests.recipes.recipe_helpers import ROOT, TINY


def _run(recipe, *args, cwd):
    # the worktree's package, not an installed copy elsewhere
    env = dict(os.environ, HYDRA_FULL_ERROR="0", PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, str(ROOT / "recipes" / f"{recipe}.py"), *args],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def test_a_multirun_goes_on_past_a_bad_point_and_exits_2_naming_it(tmp_path):
    sweep = tmp_path / "sweep"
    tiny = [o for o in TINY if not o.startswith(("algo.max_iterations", "algo.epochs"))]
    out = _run("ppo_teacher", "-m", "model=mlp_small", "algo.lr=-1,0.001", *tiny, "algo.max_iterations=1",
               "algo.epochs=1", f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert out.returncode == 2, out.stderr[-3000:]
    lines = [ln for ln in out.stderr.splitlines() if ": error:" in ln or "sweep jobs failed" in ln]
    assert lines == ["ppo_teacher: error: algo.lr must be a finite number > 0, got -1",
                     "ppo_teacher: 1 of 2 sweep jobs failed: #0 (algo.lr=-1): "
                     "ppo_teacher: error: algo.lr must be a finite number > 0, got -1"]
    assert (sweep / "1" / "checkpoints" / "last.pt").is_file()  # the good point ran to its end
    assert not (sweep / "0").exists()  # the refused one left nothing


def test_student_help_lists_its_own_groups_and_describes_the_fields(tmp_path):
    out = _run("student", "--help", cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    text = out.stdout
    assert text.startswith("Phase 2: distil the depth student from a teacher checkpoint by DAgger.")
    groups = text.split("== Config groups (group=option) ==")[1].split("==")[0]
    assert [ln.split(":")[0].strip() for ln in groups.splitlines() if ln.strip()] == ["logger", "env"]  # no model
    assert "  teacher_physics=privileged" in text and "the labelling teacher's physics latent" in text
