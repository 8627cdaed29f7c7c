import os

# One Taichi thread per test process (the simulator gives bit-identical results on any number of threads,
# tests/test_sim.py checks it), so that `pytest -n 2` uses both cores without oversubscribing them.
os.environ.setdefault("SANDSIM_TAICHI_THREADS", "1")
# Settled piles are cached (sandsim.world.sim.pile_cache) in a folder of this test run, not the user's cache.
if "SANDSIM_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["SANDSIM_CACHE_DIR"] = tempfile.mkdtemp(prefix="sandsim-test-cache-")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from planners.heightmap import Grid  # noqa: E402


@pytest.fixture
def grid() -> Grid:
    """The paper's observation grid: 0.5 m x 0.5 m at 2 cm."""
    return Grid.for_workspace((0.5, 0.5), 0.02)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
