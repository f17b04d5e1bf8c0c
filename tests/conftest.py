import os

# Offscreen rendering on machines without a display (software EGL on CPU).
os.environ.setdefault("MUJOCO_GL", "egl")

# conf/'s YAML builds on the config dataclasses' defaults in Hydra's ConfigStore: the
# recipes register them on import; the tests that compose conf/ directly need them too.
from parkour_torchrl.configs import register_configs  # noqa: E402

register_configs()


import signal  # noqa: E402

import pytest  # noqa: E402


def _sigint_for_the_test(handler):
    previous = signal.signal(signal.SIGINT, handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt, as in a foreground shell, for the test's duration.

    A suite started with ``&`` (or by a tool that does) inherits SIGINT ignored, and the
    library leaves an ignored signal ignored; the tests that press Ctrl-C need it live.
    """
    yield from _sigint_for_the_test(signal.default_int_handler)


@pytest.fixture
def sigint_ignored():
    """SIGINT ignored for the test's duration, as a job started with ``&`` inherits it."""
    yield from _sigint_for_the_test(signal.SIG_IGN)
