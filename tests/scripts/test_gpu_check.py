"""scripts/gpu_check.sh within the device's limits, rehearsed with a stand-in Python.

The stand-in answers every step at once (and hangs in the env benchmark, or fails the
smoke stage), so that the flow itself is tested in seconds: per-step timeouts, the
smoke stage gating the rest, the exit trap that always writes summary.md and packs the
rest into one archive, and what comes back fitting the device tool's file limits
(8 files, 2 folders down, plain names). The real flow on Warp's CPU kernels is the
rehearsal in docs/gpu.md.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import pytest

from tests.recipes.recipe_helpers import load_script

ROOT = Path(__file__).resolve().parents[2]
summary = load_script("gpu_check_summary")

FAKE = r"""#!/usr/bin/env bash
# a stand-in for python: the real one for the script's own helpers, instant answers for the steps
case "$*" in
  *gpu_check_summary.py*|-c*) exec "$REAL_PYTHON" "$@" ;;
esac
case "$1" in
  -) cat > /dev/null; echo '{"device": "stand-in", "torch": "0"}' > "$2" ;;
  scripts/gpu_smoke.py)
    # as Warp 1.20 prints them: two spaces before the parenthesis
    echo "Module mujoco_warp._src.smooth 1a2b3c4 load on device 'cpu' took 1500.00 ms  (compiled)"
    echo "Module mujoco_warp._src.smooth 1a2b3c4 load on device 'cpu' took 3.00 ms (cached)"
    if [ "${FAKE_SMOKE:-ok}" = hang ]; then  # cold compiles: warp ok, then cut short
      echo '{"warp": {"ok": true}}' > "$2"; sleep 120
    elif [ "${FAKE_SMOKE:-ok}" = ok ]; then
      echo '{"warp": {"ok": true}, "paper_grid": {"ok": true, "graph": {"seconds": 1, "uses_graph": false,
      "diverged": 0, "overflows": {}}, "eager": {"seconds": 1, "diverged": 0}, "max_qpos_difference": 0},
      "depth": {"ok": true}}' > "$2"
    else
      echo '{"warp": {"ok": false, "error": "RuntimeError: no CUDA driver"}}' > "$2"
    fi ;;
  -m)
    case "$2" in
      parkour_torchrl.benchmarks.envs) [ "${FAKE_HANG:-}" = 1 ] && sleep 120; echo "[]" > "${@: -1}" ;;
      *) echo "stand-in $*" ;;
    esac ;;
  recipes/ppo_teacher.py)
    for arg; do case "$arg" in hydra.run.dir=*) dir=${arg#hydra.run.dir=} ;; esac; done
    mkdir -p "$dir/checkpoints" "$dir/logs"
    echo checkpoint > "$dir/checkpoints/last.pt"; echo log > "$dir/logs/train.txt" ;;
  scripts/weights_only.py) echo weights > "$3" ;;
  *) echo "stand-in $*" ;;
esac
"""


def _run(tmp_path: Path, **env) -> tuple[subprocess.CompletedProcess | None, Path]:
    fake = tmp_path / "python"
    fake.write_text(FAKE)
    fake.chmod(0o755)
    out = tmp_path / "OUT" / "gpu_check"
    variables = {**os.environ, "PYTHON": str(fake), "REAL_PYTHON": sys.executable, "DEVICE": "cpu",
                 "MAX_STEP_S": "3", "STAGE": str(tmp_path / "stage"), "SITE": str(tmp_path / "site"),
                 "PYTHONPATH": str(ROOT), **env}
    done = subprocess.run(["bash", "scripts/gpu_check.sh", str(out)], cwd=ROOT, env=variables, capture_output=True,
                          text=True, timeout=90)
    return done, out


def _steps(out: Path) -> dict[str, str]:
    text = (out / "summary.md").read_text()
    return dict(re.findall(r"^\| (\w+) \| ([^|]+?) \| \d+ \| \d+ \|$", text, flags=re.M))


def test_a_hung_step_times_out_and_the_trap_leaves_a_summary_and_one_archive_within_the_limits(tmp_path):
    done, out = _run(tmp_path, FAKE_HANG="1")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["gpu_check.tar.gz", "log.txt", "steps.tsv", "summary.md",
                                                      "teacher_moe_weights.pt"]
    assert summary.check_limits(tmp_path / "OUT") == []
    steps = _steps(out)
    assert steps["env_benchmark"] == "timed out" and steps["smoke"] == "ok" and steps["train"] == "ok"
    assert steps["weights"] == "ok" and steps["evaluate"] == "ok"
    text = (out / "summary.md").read_text()
    assert "| mujoco_warp._src.smooth | 1 | 1.5 | 2 |" in text  # Warp's compile time per module
    with tarfile.open(out / "gpu_check.tar.gz") as tar:
        names = set(tar.getnames())
    assert {"./smoke.json", "./env_benchmark.log", "./system.json", "./teacher/logs/train.txt"} <= names
    assert "./teacher/checkpoints/last.pt" not in names and "./summary.md" not in names


def test_a_failed_smoke_stage_skips_the_rest(tmp_path):
    done, out = _run(tmp_path, FAKE_SMOKE="fail")
    assert done.returncode == 1
    steps = _steps(out)
    assert steps["smoke"] == "ok" and steps["train"] == "skipped (the smoke stage failed)"
    assert "- warp: FAILED, RuntimeError: no CUDA driver" in (out / "summary.md").read_text()
    assert summary.check_limits(tmp_path / "OUT") == []


def test_a_smoke_stage_cut_short_by_the_clock_goes_on(tmp_path):
    done, out = _run(tmp_path, FAKE_SMOKE="hang")
    assert done.returncode == 0
    steps = _steps(out)
    assert steps["smoke"] == "timed out" and steps["train"] == "ok" and steps["env_benchmark"] == "ok"


def test_the_trap_summarises_a_run_stopped_by_a_signal(tmp_path):
    fake = tmp_path / "python"
    fake.write_text(FAKE)
    fake.chmod(0o755)
    out = tmp_path / "OUT" / "gpu_check"
    env = {**os.environ, "PYTHON": str(fake), "REAL_PYTHON": sys.executable, "DEVICE": "cpu", "MAX_STEP_S": "30",
           "FAKE_HANG": "1", "STAGE": str(tmp_path / "stage"), "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(["bash", "scripts/gpu_check.sh", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and "env_benchmark (limit" not in _read(out / "log.txt"):
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGTERM)  # as timeout(1) or a person would stop it
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert (out / "summary.md").is_file() and (out / "gpu_check.tar.gz").is_file()
    assert "stopped by a signal in env_benchmark" in (out / "log.txt").read_text()
    assert _steps(out)["env_benchmark"] == "stopped by a signal"
    assert summary.check_limits(tmp_path / "OUT") == []


def _read(path: Path) -> str:
    return path.read_text() if path.is_file() else ""


def test_check_limits_names_what_would_not_come_back(tmp_path):
    (tmp_path / "a" / "b" / "c").mkdir(parents=True)
    (tmp_path / "a" / "b" / "c" / "deep.txt").write_text("x")
    (tmp_path / "bad name.txt").write_text("x")
    for i in range(8):
        (tmp_path / f"f{i}").write_text("x")
    problems = summary.check_limits(tmp_path)
    assert any("more than 2 folders down" in p for p in problems)
    assert any("bad name.txt: a name outside" in p for p in problems)
    assert any(p.startswith("10 files, over 8") for p in problems)


def test_the_wheels_are_the_versions_the_venv_resolves_and_fit_two_calls():
    text = (ROOT / "scripts" / "gpu_wheels.sh").read_text()
    pins = dict(re.findall(r"([A-Za-z0-9_.-]+)==([0-9][A-Za-z0-9.]*)", text.split("WHEELS=(", 1)[1].split(")", 1)[0]))
    assert {"torchrl", "tensordict", "warp-lang", "mujoco-warp", "mujoco", "hydra-core"} <= set(pins)
    for name, version in pins.items():
        try:
            installed = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pytest.skip(f"{name} is not installed here")
        assert installed == version, f"gpu_wheels.sh pins {name}=={version}; the .venv resolves {installed}"
    # warp.so alone travels (warp-clang.so only compiles CPU kernels), in two parts
    assert 'tarfile.TarInfo("warp.so")' in text and "part1" in text and "part2" in text
    check = (ROOT / "scripts" / "gpu_check.sh").read_text()
    assert "call1" in check and "call2" in check and "call3" not in check + text


def test_the_two_calls_carry_every_wheel_and_warp_so_joins_back(tmp_path):
    import shutil
    import zipfile

    wheels = tmp_path / "wheels"
    (wheels / "download").mkdir(parents=True)
    library = os.urandom(300_000)  # incompressible: the cut is by bytes
    with zipfile.ZipFile(wheels / "download" / "warp_lang-1.20.1-py3-none-manylinux_2_28_x86_64.whl", "w") as z:
        z.writestr("warp/__init__.py", "__version__ = '1.20.1'\n")
        z.writestr("warp/bin/warp.so", library)
        z.writestr("warp/bin/warp-clang.so", b"llvm" * 1000)
        z.writestr("warp/examples/example.py", "")
    (wheels / "download" / "other-1.0-py3-none-any.whl").write_bytes(os.urandom(100_000))
    env = {**os.environ, "PYTHON": sys.executable, "SITE": str(tmp_path / "site"), "STAGE": str(tmp_path / "stage"),
           "CHECK_IMPORTS": "0"}
    script = str(ROOT / "scripts" / "gpu_wheels.sh")
    subprocess.run(["bash", script, "--split", str(wheels)], env=env, check=True, capture_output=True, timeout=120)
    call1, call2 = (sorted(p.name for p in (wheels / c).iterdir()) for c in ("call1", "call2"))
    assert call1 == ["other-1.0-py3-none-any.whl", "warp_bin.tar.xz.part1", "warp_lang-1.20.1-py3-none-manylinux_2_28_x86_64.whl"]
    assert call2 == ["warp_bin.tar.xz.part2"]
    with zipfile.ZipFile(wheels / "call1" / call1[2]) as slim:
        assert slim.namelist() == ["warp/__init__.py"]  # no native library, no CPU compiler, no examples
    sizes = [sum(p.stat().st_size for p in (wheels / c).iterdir()) for c in ("call1", "call2")]
    assert abs(sizes[0] - sizes[1]) < 0.05 * sum(sizes)  # the two calls as even as they can be

    missing = subprocess.run(["bash", script, "--install-call2", str(wheels)], env=env, capture_output=True, text=True)
    assert missing.returncode == 2 and "call 1's files are gone" in missing.stderr
    (tmp_path / "site" / "warp" / "bin").mkdir(parents=True)  # what call 1's pip install leaves
    (tmp_path / "site" / "warp" / "__init__.py").write_text("")
    (tmp_path / "stage").mkdir()
    shutil.copy(wheels / "call1" / "warp_bin.tar.xz.part1", tmp_path / "stage")
    subprocess.run(["bash", script, "--install-call2", str(wheels)], env=env, check=True, capture_output=True,
                   timeout=120)
    assert (tmp_path / "site" / "warp" / "bin" / "warp.so").read_bytes() == library
