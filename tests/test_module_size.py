"""Files that are one thing (issue 27, item 6): no module of the package over 600 lines.

Splitting a module by job keeps each file readable at one sitting; a new long module, or
a split one growing back, fails here.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "parkour_torchrl"
MAX_LINES = 600


def _lengths() -> dict[str, int]:
    return {path.relative_to(ROOT).as_posix(): len(path.read_text().splitlines()) for path in ROOT.rglob("*.py")}


def test_no_module_is_over_600_lines():
    long = {name: n for name, n in _lengths().items() if n > MAX_LINES}
    assert long == {}


def test_the_split_modules_are_well_under_the_limit():
    lengths = _lengths()
    for name in ("terrain/grid.py", "terrain/pool.py", "modules/moe.py", "modules/moe_dispatch.py",
                 "modules/moe_module.py", "modules/teacher.py", "modules/teacher_inputs.py", "utils/recipe_main.py",
                 "utils/resume.py", "utils/training_loop.py", "envs/levels.py", "envs/reset_obs.py"):
        assert lengths[name] <= 500, (name, lengths[name])
    # the env composing its parts: what is left is the EnvBase methods and the wiring between them
    assert lengths["envs/parkour_env.py"] <= 550, lengths["envs/parkour_env.py"]
