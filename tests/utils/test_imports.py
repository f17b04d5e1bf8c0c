"""utils.imports: the user's modules and objects named in a config."""

import importlib.util
import sys

import pytest

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.imports import import_module, import_object


def test_a_python_file_is_imported_once_whatever_name_loaded_it_first(tmp_path):
    path = tmp_path / "user_defs.py"
    path.write_text("COUNT = [0]\nCOUNT[0] += 1\nclass Net:\n    pass\n")
    spec = importlib.util.spec_from_file_location("loaded_by_the_user", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["loaded_by_the_user"] = module
    spec.loader.exec_module(module)
    try:
        assert import_module(str(path)) is module
        assert import_object(f"{path}:Net") is module.Net
        assert module.COUNT == [1]
    finally:
        del sys.modules["loaded_by_the_user"]


def test_bad_specs_name_the_setting_and_the_value(tmp_path):
    with pytest.raises(ConfigError, match=r"model.network: cannot import '.*missing.py'"):
        import_object(f"{tmp_path}/missing.py:Net", setting="model.network")
    (tmp_path / "defs.py").write_text("X = 1\n")
    with pytest.raises(ConfigError, match=r"has no 'Y'"):
        import_object(f"{tmp_path}/defs.py:Y", setting="model.network")
