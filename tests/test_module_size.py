"""Files that are one thing (issue 27, item 6): no module of the package over 600 lines.

Splitting a module by job keeps each file readable at one sitting; the test names the
modules that are still longer while their split is under way, so that a new long module
or a split one growing back fails here.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "parkour_torchrl"
MAX_LINES = 600
#: Modules still over the limit, each awaiting its own split (issue 27, item 6).
STILL_LONG = {"envs/parkour_env.py", "utils/runs.py"}


def _lengths() -> dict[str, int]:
    return {path.relative_to(ROOT).as_posix(): len(path.read_text().splitlines()) for path in ROOT.rglob("*.py")}


def test_no_module_is_over_600_lines_but_those_awaiting_a_split():
    long = {name: n for name, n in _lengths().items() if n > MAX_LINES}
    assert set(long) <= STILL_LONG, {name: n for name, n in long.items() if name not in STILL_LONG}


def test_the_split_modules_are_well_under_the_limit():
    lengths = _lengths()
    for name in ("terrain/grid.py", "terrain/pool.py", "modules/moe.py", "modules/moe_dispatch.py",
                 "modules/moe_module.py", "modules/teacher.py", "modules/teacher_inputs.py"):
        assert lengths[name] <= 500, (name, lengths[name])
