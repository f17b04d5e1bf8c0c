import os

# Offscreen rendering on machines without a display (software EGL on CPU).
os.environ.setdefault("MUJOCO_GL", "egl")

# conf/'s YAML builds on the config dataclasses' defaults in Hydra's ConfigStore: the
# recipes register them on import; the tests that compose conf/ directly need them too.
from parkour_torchrl.configs import register_configs  # noqa: E402

register_configs()
