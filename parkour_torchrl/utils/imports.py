"""Your own code named in a config: modules to import first, and an object by its import spec.

A recipe's configuration is YAML, a custom actor network or terrain type is Python: these
two functions are how a config reaches the user's code without editing the library.

* ``imports: [my_project.terrains, path/to/file.py]``: modules imported before anything
  is built, for what registers itself on import (a ``@register_terrain_type`` class);
* ``"my_project.nets:ResidualMLP"`` or ``"examples/custom_actor.py:ResidualMLP"``: one
  object, from a module on ``sys.path`` or from a Python file (relative to the working
  directory), as :func:`import_object` resolves it.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from parkour_torchrl.errors import ConfigError

__all__ = ["import_module", "import_modules", "import_object"]


def import_module(name: str, *, setting: str = "imports") -> Any:
    """Imports ``name``: a dotted module on ``sys.path``, or a ``.py`` file (its path).

    A file is imported once: a module already loaded from it (under any name, e.g. by
    the user's own ``importlib`` or a second spec naming it) is returned, so that its
    terrain types are not registered twice.

    Raises:
        ConfigError: naming ``setting`` and ``name``, when it cannot be imported.

    Examples:
        >>> import_module("json").__name__
        'json'
        >>> import_module("no_such_module_xyz", setting="model.network")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: model.network: cannot import 'no_such_module_xyz' (No module named 'no_such_module_xyz'); give a module on sys.path (package.module) or a Python file (path/to/file.py)
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{setting} must name a module (package.module) or a Python file, got {name!r}")
    try:
        if name.endswith(".py"):
            path = Path(name).resolve()
            if not path.is_file():
                raise ImportError(f"no file {path}")
            loaded = _module_of_file(path)
            if loaded is not None:  # imported already, under whatever name: its registrations stand
                return loaded
            module_name = "parkour_torchrl_user." + "_".join(path.with_suffix("").parts[1:])
            spec = importlib.util.spec_from_file_location(module_name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[module_name] = module  # before exec: dataclasses look their module up there
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[module_name]
                raise
            return module
        return importlib.import_module(name)
    except ImportError as error:
        raise ConfigError(f"{setting}: cannot import {name!r} ({error}); give a module on sys.path "
                          f"(package.module) or a Python file (path/to/file.py)") from None


def _module_of_file(path: Path) -> Any:
    """The module in ``sys.modules`` loaded from ``path``, or ``None``."""
    for module in list(sys.modules.values()):
        file = getattr(module, "__file__", None)
        if file is not None and Path(file).resolve() == path:
            return module
    return None


def import_modules(names: Iterable[str] | None, *, setting: str = "imports") -> None:
    """Imports every module of ``names`` (see :func:`import_module`); ``None`` or ``[]`` imports nothing.

    Examples:
        >>> import_modules(["json", "math"])
        >>> import_modules("json")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: imports must be a list of modules or Python files, got 'json'
    """
    if names is None:
        return
    if isinstance(names, str) or not isinstance(names, Iterable):
        raise ConfigError(f"{setting} must be a list of modules or Python files, got {names!r}")
    for name in names:
        import_module(name, setting=setting)


def import_object(spec: str, *, setting: str = "object") -> Any:
    """The object named by ``spec``, ``"<module or file.py>:<name>"`` (``name`` may be dotted).

    Raises:
        ConfigError: naming ``setting`` and ``spec``, when it is malformed, its module
            cannot be imported or it has no such attribute.

    Examples:
        >>> import_object("collections:OrderedDict").__name__
        'OrderedDict'
        >>> import_object("collections.OrderedDict", setting="model.network")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: model.network must be '<module or file.py>:<name>', got 'collections.OrderedDict'
    """
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise ConfigError(f"{setting} must be '<module or file.py>:<name>', got {spec!r}")
    module_name, attribute = spec.split(":")
    obj = import_module(module_name, setting=setting)
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"{setting}: {module_name!r} has no {attribute!r} (in {spec!r})")
        obj = getattr(obj, part)
    return obj
