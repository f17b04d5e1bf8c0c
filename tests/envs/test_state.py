import pytest
import torch

from parkour_torchrl.sim.ops import squared_norm


@pytest.mark.parametrize("width", [2, 3])
def test_squared_norm_equals_square_sum_bitwise_on_strided_sensor_views(width):
    # the env reads forces as strided views of the sensor rows; rewards and contacts
    # threshold squared norms, so the unrolled sum must give ATen's bits exactly
    gen = torch.Generator().manual_seed(0)
    scales = torch.logspace(-4, 4, 4, dtype=torch.float64)
    rows = torch.randn(20000, 9, 4, generator=gen, dtype=torch.float64) * scales
    forces = rows[..., 1 : 1 + width]
    assert not forces.is_contiguous()
    assert torch.equal(squared_norm(forces), forces.square().sum(-1))
    assert torch.equal(squared_norm(forces.contiguous().float()), forces.contiguous().float().square().sum(-1))


def test_quat_to_matrix_copies_its_constants_once_per_device_and_dtype():
    # on a GPU each .to() of a host constant is a blocking host-to-device copy; the float32
    # state of mujoco_warp converts the float64 constants on the CPU the same way
    from torch.overrides import TorchFunctionMode

    from parkour_torchrl.sim.ops import quat_to_matrix

    class CountCopies(TorchFunctionMode):
        copies = 0

        def __torch_function__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if func is torch.Tensor.to and out is not args[0]:
                CountCopies.copies += 1
            return out

    quat = torch.tensor([[0.7071068, 0.0, 0.0, 0.7071068]] * 3, dtype=torch.float32)
    first = quat_to_matrix(quat)  # the first call on a (device, dtype) converts them
    with CountCopies():
        again = quat_to_matrix(quat)
    assert CountCopies.copies == 0 and torch.equal(first, again)
    assert again.dtype == torch.float32 and quat_to_matrix(quat.double()).dtype == torch.float64
