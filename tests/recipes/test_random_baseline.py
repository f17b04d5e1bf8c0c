"""The random-policy baseline recipe, launched as a user launches it."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[2]


def test_random_baseline_runs_on_the_teachers_config_and_writes_its_json(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "random_baseline.py"), "algo.max_iterations=1", "env.num_envs=4",
         "algo.steps_per_env=4", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    metrics = json.loads((tmp_path / "random_baseline.json").read_text())
    assert "rollout/reward" in metrics
