import os

# Offscreen rendering on machines without a display (software EGL on CPU).
os.environ.setdefault("MUJOCO_GL", "egl")
