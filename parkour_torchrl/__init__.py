"""parkour_torchrl: TorchRL components for vision-based quadruped parkour with sparse MoE actors.

The subpackages hold the pieces (``envs``, ``transforms``, ``modules``, ``objectives``,
...). The extension points are also named here, imported on first use so that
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
