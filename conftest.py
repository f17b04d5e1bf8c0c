"""Root pytest hooks, for the docstring examples of parkour_torchrl (``--doctest-modules``)."""

from __future__ import annotations

import importlib.util

import pytest

#: Modules whose examples need an optional extra: name -> the package the extra installs.
OPTIONAL_EXTRA_MODULES = {"parkour_torchrl.envs.rsl_rl": "rsl_rl"}


def pytest_collection_modifyitems(config, items):
    # An example of an optional extra runs where the extra is installed and is skipped, not
    # failed, where it is not (CI installs the test and gpu extras only).
    for item in items:
        for module, package in OPTIONAL_EXTRA_MODULES.items():
            if item.nodeid.startswith("parkour_torchrl/") and module in item.name and \
                    importlib.util.find_spec(package) is None:
                item.add_marker(pytest.mark.skip(reason=f"{module}'s example needs {package} (its optional extra)"))
