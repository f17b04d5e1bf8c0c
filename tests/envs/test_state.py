import pytest
import torch

from parkour_torchrl.envs.state import squared_norm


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
