#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian machine: system GL libraries for headless
# MuJoCo rendering, a virtual environment in .venv, and the package with its test
# extra. Re-running it is cheap: pip is skipped while pyproject.toml is unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[setup] installing ${missing[*]} (software EGL for offscreen rendering)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq && $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  python3 -m venv .venv
fi
stamp=.venv/.parkour_torchrl_installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "[setup] installing parkour-torchrl and its dependencies into .venv (a few minutes the first time)"
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first and pinned, so that no dependency can pull a different (CUDA) build.
  .venv/bin/python -m pip install -q "torch==2.13.0"
  # gpu: mujoco-warp, whose backend the tests run on Warp's CPU kernels
  .venv/bin/python -m pip install -q -e ".[test,gpu]"
  echo "$want" > "$stamp"
fi
