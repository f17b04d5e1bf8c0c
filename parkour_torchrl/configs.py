"""The recipes' structured configs: the config dataclasses' defaults in Hydra's ``ConfigStore``.

Each config group's YAML in ``conf/`` starts from a dataclass's defaults and lists only
what differs: ``conf/env/*.yaml`` from ``base_parkour_env``
(:class:`~parkour_torchrl.envs.ParkourEnvConfig`, its terrain, randomisation and
curriculum expanded so that every field can be set from the command line),
``conf/algo/*.yaml`` from ``base_ppo`` (:class:`~parkour_torchrl.utils.recipe_config.PPOConfig`),
``conf/student.yaml`` from ``base_student`` (``algo``:
:class:`~parkour_torchrl.utils.recipe_config.DAggerConfig`, ``student``:
:class:`~parkour_torchrl.utils.recipe_config.StudentNetConfig`). The nodes hold the
defaults untyped: the dataclass checks type and range when it is built from the composed
config, with one line naming the field (OmegaConf's own typing would turn
``algo.adaptive_kl=1`` into ``true`` and refuse ``noise=maybe`` with a traceback-like
report before the recipe could name it). :data:`TEACHER_SECTIONS` and
:data:`STUDENT_SECTIONS` are what the recipes' ``--help`` describes each field from.

Call :func:`register_configs` before composing ``conf/`` (the recipes do it on import).

Examples:
    >>> register_configs()
    >>> from hydra.core.config_store import ConfigStore
    >>> ConfigStore.instance().load("algo/base_ppo.yaml").node.lr
    0.0002
"""

from __future__ import annotations

from typing import Any

from parkour_torchrl.envs.config import ParkourEnvConfig
from parkour_torchrl.envs.randomization import Randomization
from parkour_torchrl.terrain import TerrainConfig
from parkour_torchrl.terrain.curriculum import Curriculum
from parkour_torchrl.utils.config import plain
from parkour_torchrl.utils.recipe_config import DAggerConfig, PPOConfig, StudentNetConfig

__all__ = ["STUDENT_SECTIONS", "TEACHER_SECTIONS", "env_defaults", "register_configs"]

#: Fields of ParkourEnvConfig that a recipe sets itself (from its own ``device`` and ``seed``).
RECIPE_SET_ENV_FIELDS = ("device", "seed")

_ENV_SECTIONS: dict[str, type] = {
    "env": ParkourEnvConfig, "env.terrain": TerrainConfig, "env.randomization": Randomization,
    "env.curriculum": Curriculum,
}
#: Dotted prefix -> the class whose docstring describes (and whose field metadata checks) the fields under it.
TEACHER_SECTIONS: dict[str, type] = {"algo": PPOConfig, **_ENV_SECTIONS}
STUDENT_SECTIONS: dict[str, type] = {"algo": DAggerConfig, "student": StudentNetConfig, **_ENV_SECTIONS}


def env_defaults() -> dict[str, Any]:
    """The env group's base: :class:`ParkourEnvConfig`'s defaults, its nested settings expanded.

    ``terrain`` is :class:`TerrainConfig`'s fields (``None``, the default, is that grid),
    ``randomization`` :class:`Randomization`'s, ``curriculum`` :class:`Curriculum`'s; the
    recipe's own ``device`` and ``seed`` are left out.

    Examples:
        >>> node = env_defaults()
        >>> node["num_envs"], node["randomization"]["com_offset"], node["curriculum"]["max_init_level"]
        (16, [-0.2, 0.2], 5)
        >>> ParkourEnvConfig(**node) == ParkourEnvConfig()
        True
    """
    built = ParkourEnvConfig().to_kwargs()  # the defaults as the config holds them, nested ones filled in
    return {key: plain(value) for key, value in built.items() if key not in RECIPE_SET_ENV_FIELDS}


def register_configs() -> None:
    """Stores the config dataclasses' defaults in Hydra's ``ConfigStore`` (again: the same nodes)."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    store.store(group="env", name="base_parkour_env", node=env_defaults())
    store.store(group="algo", name="base_ppo", node=PPOConfig.defaults())
    store.store(name="base_student", node={"algo": DAggerConfig.defaults(), "student": StudentNetConfig.defaults()})
