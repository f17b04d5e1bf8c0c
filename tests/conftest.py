import os

# Offscreen rendering on machines without a display (software EGL on CPU).
os.environ.setdefault("MUJOCO_GL", "egl")

# conf/'s YAML builds on the config dataclasses' defaults in Hydra's ConfigStore: the
# recipes register them on import; the tests that compose conf/ directly need them too.
from parkour_torchrl.configs import register_configs  # noqa: E402

register_configs()


import signal  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt, as in a foreground shell, for the test's duration.

    A suite started with ``&`` (or by a tool that does) inherits SIGINT ignored, and the
    library leaves an ignored signal ignored; the tests that press Ctrl-C need it live.
    """
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)
