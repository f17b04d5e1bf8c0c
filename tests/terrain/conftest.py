import pytest

from parkour_torchrl.terrain import TerrainConfig, TerrainGrid


@pytest.fixture(scope="session")
def grid() -> TerrainGrid:
    """The default grid (10 x 10 tiles, every type)."""
    return TerrainGrid(TerrainConfig(), seed=0)
