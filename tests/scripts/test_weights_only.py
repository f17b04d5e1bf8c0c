"""scripts/weights_only.py: bad input is one line and exit status 2."""

import pytest
import torch

from parkour_torchrl.utils import load_checkpoint, make_training_checkpoint, save_checkpoint
from tests.recipes.recipe_helpers import load_script

script = load_script("weights_only")


def _checkpoint(path):
    net = torch.nn.Linear(2, 2)
    net.config = {"actor_name": "mlp_small", "actor_kwargs": {}}
    opt = torch.optim.Adam(net.parameters())
    return save_checkpoint(make_training_checkpoint(iteration=3, model=net, optimizers={"ppo": opt}), path)


def test_copies_a_checkpoint_without_its_optimizers(tmp_path):
    target = script.main([str(_checkpoint(tmp_path / "last.pt")), str(tmp_path / "copy.pt")])
    copy = load_checkpoint(target)
    assert copy["weights_only"] and copy["iteration"] == 3 and "optimizers" not in copy


@pytest.mark.parametrize("case", ["missing", "not_a_checkpoint", "target_unwritable"])
def test_bad_input_is_one_line_and_exit_status_2(tmp_path, capsys, case):
    source, target = tmp_path / "last.pt", tmp_path / "copy.pt"
    if case == "missing":
        message = f"no checkpoint at {source}"
    elif case == "not_a_checkpoint":
        source.write_text("not a checkpoint")
        message = "cannot be read"
    else:
        _checkpoint(source)
        (tmp_path / "a_file").write_text("")
        target = tmp_path / "a_file" / "copy.pt"
        message = f"cannot write checkpoint {target}"
    with pytest.raises(SystemExit) as exit_info:
        script.main([str(source), str(target)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("weights_only: error: ") and message in err and "\n" not in err
