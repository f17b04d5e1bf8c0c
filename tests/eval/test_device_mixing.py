"""Evaluation code makes its tensors on the env's device (a CUDA env crashed at its first step).

Without a GPU the default device and the env's are both the CPU, so a tensor made
without ``device=`` mixes silently; :func:`tests.device_mixing.foreign_default_device`
puts such tensors of the audited files on ``meta`` instead, which torch refuses to mix
with the env's CPU tensors as it refuses CPU with CUDA.
"""

import os

import pytest
import torch
from torchrl.envs import TransformedEnv

import parkour_torchrl.eval as eval_package
from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.eval import evaluate_locomotion, evaluate_parkour, parkour_env_kwargs, zero_action_policy
from parkour_torchrl.modules.teacher import teacher_env_transforms
from tests.device_mixing import foreign_default_device

EVAL_DIR = os.path.dirname(eval_package.__file__)
GRID = {"num_rows": 2, "num_cols": 2, "types": ["flat", "gap"], "weights": [0.5, 0.5]}


def _env(num_envs=4, **kwargs):
    return TransformedEnv(ParkourEnv(num_envs=num_envs, num_threads=1, seed=0, **{"terrain": GRID, **kwargs}),
                          teacher_env_transforms(noise=False))


def test_the_check_turns_a_device_less_tensor_of_an_audited_file_into_a_mixing_error(tmp_path):
    # the bug of eval/locomotion.py before the fix, in a file of its own
    path = tmp_path / "audited.py"
    path.write_text("import torch\n"
                    "def goals(env_goal_index):\n"
                    "    goals = torch.zeros(env_goal_index.shape[0], dtype=torch.long)\n"
                    "    return torch.where(env_goal_index > 0, env_goal_index, goals)\n")
    namespace = {}
    exec(compile(path.read_text(), str(path), "exec"), namespace)
    index = torch.arange(4)
    assert namespace["goals"](index).tolist() == [0, 1, 2, 3]  # on one device nothing shows
    with foreign_default_device(str(tmp_path)) as check:
        with pytest.raises(RuntimeError, match="device"):
            namespace["goals"](index)
        assert torch.zeros(3).device.type == "cpu"  # this file is not audited
        assert torch.tensor(1.0).device.type == "cpu"  # scalars mix with CUDA tensors
    assert check.moved == ["audited.py: zeros"]


@pytest.mark.parametrize("levels", ["initial", "spread"])
def test_evaluate_locomotion_makes_its_tensors_on_the_env_device(levels):
    with foreign_default_device(EVAL_DIR) as check:
        result = evaluate_locomotion(lambda: _env(), zero_action_policy(), seconds=0.1, levels=levels)
    assert result["num_envs"] == 4 and check.moved == []


def test_the_box_benchmark_and_the_parkour_evaluation_make_their_tensors_on_the_env_device():
    from parkour_torchrl.eval import box_env_kwargs, run_box_benchmark

    box = box_env_kwargs({"num_threads": 1}, trials=2)
    kwargs = parkour_env_kwargs({"terrain": GRID}, per_tile=1, seconds=0.1)
    with foreign_default_device(EVAL_DIR) as check:
        boxes = run_box_benchmark(lambda: ParkourEnv(seed=0, **box), zero_action_policy(), time_limit=0.1)
        parkour = evaluate_parkour(lambda: _env(**kwargs), zero_action_policy(), seconds=0.1)
    assert len(boxes["trials"]) == 2 and len(parkour["by_tile"]) == 4 and check.moved == []


def test_the_deployed_torque_limit_makes_its_constants_on_the_action_device():
    import parkour_torchrl.deploy as deploy_package
    from parkour_torchrl.deploy.policy import torque_limited_targets

    action, proprio = torch.full((2, 12), 9.0), torch.zeros(2, 48)
    with foreign_default_device(os.path.dirname(deploy_package.__file__)) as check:
        target, clipped = torque_limited_targets(action, proprio)
    assert target.shape == (2, 12) and check.moved == []
