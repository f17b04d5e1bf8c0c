"""What the recipe tests share: loading a recipe or script as a module, composing its config, a tiny teacher."""

import importlib.util
from pathlib import Path

from hydra import compose, initialize_config_dir

ROOT = Path(__file__).parents[2]
#: The teacher recipe's smallest run: 4 envs x 8 steps, 2 iterations.
# update_threads=1: the recorded smoke run (tests/reference_runs.py) must not depend on the machine's cores
TINY = ["env.num_envs=4", "algo.steps_per_env=8", "update_threads=1", "algo.max_iterations=2", "seed=0", "logger=csv",
        "algo.epochs=2", "algo.num_minibatches=2"]


def interrupted_on_call(func, n: int = 2):
    """``func`` that raises ``KeyboardInterrupt`` (a Ctrl-C) as its ``n``-th call begins."""
    calls = []

    def wrapper(*args, **kwargs):
        calls.append(1)
        if len(calls) == n:
            raise KeyboardInterrupt
        return func(*args, **kwargs)

    return wrapper


def _load(path: Path, module_name: str):
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_recipe(name: str):
    """``recipes/<name>.py`` as a module."""
    return _load(ROOT / "recipes" / f"{name}.py", f"{name}_recipe")


def load_script(name: str):
    """``scripts/<name>.py`` as a module."""
    return _load(ROOT / "scripts" / f"{name}.py", name)


def compose_config(config_name: str, *overrides: str):
    """``conf/<config_name>.yaml`` with ``overrides``, as Hydra composes it for the recipe."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


def train_tiny_teacher(run_dir: Path) -> Path:
    """``checkpoints/last.pt`` of a 2-iteration mlp_small teacher run on 4 envs in ``run_dir``."""
    load_recipe("ppo_teacher").train(compose_config("ppo_teacher", "model=mlp_small", *TINY), run_dir)
    return run_dir / "checkpoints" / "last.pt"
