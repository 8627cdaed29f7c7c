import numpy as np
import pytest

from planners.heightmap import Grid


@pytest.fixture
def grid() -> Grid:
    """The paper's observation grid: 0.5 m x 0.5 m at 2 cm."""
    return Grid.for_workspace((0.5, 0.5), 0.02)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
