"""parkour_torchrl: TorchRL components for vision-based quadruped parkour with sparse MoE actors.

The subpackages hold the pieces, in layers: a module imports its own subpackage and
those of lower layers only, never one beside or above it (``tests/test_import_graph.py``
checks every import statement, function-level and type-hint ones included). Top to bottom:

1. ``configs``: the recipes' structured configs (the config dataclasses' defaults in Hydra's
   ``ConfigStore``, which ``conf/``'s YAML builds on);
2. ``benchmarks`` / ``deploy``: the throughput mains; the exported policy and the sim-to-sim trial;
3. ``eval`` / ``objectives``: rollouts, benchmarks and statistics of trained policies; the PPO
   and DAgger losses;
4. ``envs`` / ``modules``: ``ParkourEnv`` with its reward and termination terms; the teacher
   and student models, actors and encoders;
5. ``utils``: settings checks, checkpoints, run folders, loggers;
6. ``sensors``: the head depth camera, rays cast through the simulator;
7. ``terrain`` / ``transforms``: the procedural grid and curriculum; the observation
   noise and depth-image transforms;
8. ``sim``: the simulator backends (``SimBackend``) and the quaternion and index math of their state;
9. ``layout``: the names and widths of every observation key;
10. ``robots``: the Go2's constants and MuJoCo model;
11. ``errors`` / ``_attributes`` / ``_parallel``: the package's exceptions and two small helpers.

The extension points are also named here, imported on first use so that
``import parkour_torchrl`` stays light:

- :class:`~parkour_torchrl.modules.TeacherModel` / :class:`~parkour_torchrl.modules.StudentModel`:
  the phase-1 and phase-2 models, on a zoo actor or any actor network of yours;
- :class:`~parkour_torchrl.modules.NetworkActor`, :func:`~parkour_torchrl.modules.aux_loss_keys`,
  :class:`~parkour_torchrl.modules.AuxiliaryLosses`: how an actor declares auxiliary
  losses that the PPO and DAgger losses add (:mod:`parkour_torchrl.modules.auxiliary`).

Examples:
    >>> import parkour_torchrl
    >>> parkour_torchrl.TeacherModel("mlp_small").name
    'mlp_small'
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "AuxiliaryLosses": "parkour_torchrl.modules.auxiliary",
    "NetworkActor": "parkour_torchrl.modules.auxiliary",
    "StudentModel": "parkour_torchrl.modules.student",
    "TeacherModel": "parkour_torchrl.modules.teacher",
    "aux_loss_keys": "parkour_torchrl.modules.auxiliary",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    # PEP 562: torch and torchrl load only when an extension point is first used.
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'parkour_torchrl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
