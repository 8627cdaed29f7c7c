"""Every task and initial distribution: volume, grid, seeding, shapes and input errors."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap
from sandsim.tasks import font
from sandsim.tasks.inits import DEFAULT_SWEEPS, INIT_NAMES, InitialDistribution
from sandsim.tasks import Gather, Image, Letter, Separate

VOLUME = 1e-3


@pytest.mark.parametrize("name", INIT_NAMES)
def test_init_volume_and_seed(name, grid):
    a = InitialDistribution(name, seed=3).heightmap(grid, VOLUME)
    b = InitialDistribution(name, seed=3).heightmap(grid, VOLUME)
    assert a.grid == grid
    assert a.volume_m3 == pytest.approx(VOLUME, rel=1e-12)
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    # Nothing in the 2 cm border along the walls (margin_m = 0.02 by default).
    assert a.heights_m[0, :].sum() == 0 and a.heights_m[-1, :].sum() == 0


@pytest.mark.parametrize("name", ["blob1", "blob2", "blob4", "gaussian", "uniform"])
def test_init_seeds_differ(name, grid):
    a = InitialDistribution(name, seed=1).heightmap(grid, VOLUME)
    b = InitialDistribution(name, seed=2).heightmap(grid, VOLUME)
    assert not np.allclose(a.heights_m, b.heights_m)


def test_init_resolution_independent():
    coarse = InitialDistribution("blob2", seed=5).heightmap(Grid.for_workspace(resolution_m=0.02), VOLUME)
    fine = InitialDistribution("blob2", seed=5).heightmap(Grid.for_workspace(resolution_m=0.005), VOLUME)
    pooled = fine.heights_m.reshape(25, 4, 25, 4).mean(axis=(1, 3))
    assert np.abs(pooled - coarse.heights_m).max() < 0.05 * coarse.heights_m.max()


def test_blob_counts(grid):
    from scipy.ndimage import label

    for name, n in (("blob1", 1), ("blob2", 2), ("blob4", 4)):
        h = InitialDistribution(name, seed=0).heightmap(grid, VOLUME).heights_m
        assert label(h > 0)[1] == n, name
    u = InitialDistribution("uniform", seed=0).heightmap(grid, VOLUME).heights_m
    assert np.count_nonzero(u) == 23 * 23


def test_default_sweeps_follow_paper():
    assert DEFAULT_SWEEPS == {"blob1": 30, "blob2": 30, "gaussian": 30, "blob4": 50, "uniform": 50}


def test_unknown_init_lists_valid():
    with pytest.raises(ValueError, match="blob1, blob2, gaussian, blob4, uniform"):
        InitialDistribution("blob7")


@pytest.fixture
def current(grid):
    return InitialDistribution("uniform", seed=0).heightmap(grid, VOLUME)


def test_gather_one_disk(current, rng):
    t = Gather(radius_m=0.08).target(current, rng)
    assert t.grid == current.grid and t.volume_m3 == pytest.approx(current.volume_m3)
    # cells hold their covered fraction of a flat-topped disk: sum(h) / max(h) cells = the disk's area
    area = t.heights_m.sum() / t.heights_m.max() * current.grid.cell_area_m2
    assert area == pytest.approx(np.pi * 0.08**2, rel=0.02)
    # different draws give different centres; a fixed task seed gives the same target
    t2 = Gather(radius_m=0.08).target(current, np.random.default_rng(99))
    assert not np.allclose(t.heights_m, t2.heights_m)
    s1 = Gather(seed=4).target(current, np.random.default_rng(1))
    s2 = Gather(seed=4).target(current, np.random.default_rng(2))
    np.testing.assert_array_equal(s1.heights_m, s2.heights_m)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_separation_disks_disjoint(n, current, rng):
    from scipy.ndimage import label

    task = Separate(n=n, radius_m=0.05, gap_m=0.04, name=f"sep{n}")
    t = task.target(current, rng)
    assert label(t.heights_m > 0)[1] == n
    c = task.centres_m
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(n)
    assert d.min() >= 2 * 0.05 + 0.04 - 1e-12
    assert t.volume_m3 == pytest.approx(current.volume_m3)


def test_separation_impossible_is_clear(current, rng):
    with pytest.raises(ValueError, match="could not place 4 disks"):
        Separate(n=4, radius_m=0.12, name="sep4").target(current, rng)


@pytest.mark.parametrize("letter", list("ETHASL"))
def test_letters_match_glyph(letter, current, rng):
    t = Letter(letter=letter).target(current, rng)
    assert t.volume_m3 == pytest.approx(current.volume_m3)
    # Pool the target onto the 5 x 7 glyph raster: filled pixels hold material, empty ones almost none.
    h = t.heights_m
    occ = h > 0.5 * h.max()
    g = font.glyph(letter)
    assert occ.sum() > 0.5 * g.sum() * (0.4 / 7 / 0.02) ** 2
    # the letter is upright: row 0 of the glyph is at high y
    top_row_cells = occ[:, occ.any(axis=0).nonzero()[0].max()]
    assert top_row_cells.any() == g[0].any()


def test_all_letters_render(current, rng):
    seen = set()
    for letter in font.LETTERS:
        t = Letter(letter=letter).target(current, rng)
        seen.add(t.heights_m.tobytes())
    assert len(font.LETTERS) == 26 and len(seen) == 26


@pytest.mark.parametrize("bad", ["1", "", "AB", "é", 3])
def test_letter_outside_az(bad):
    with pytest.raises(ValueError, match="A-Z"):
        Letter(letter=bad)


def test_image_png_and_npy(tmp_path, current, rng):
    from PIL import Image as PILImage

    mask = np.zeros((40, 40), dtype=np.uint8)
    mask[5:15, 5:35] = 255  # a bar along the top
    PILImage.fromarray(mask).save(tmp_path / "bar.png")
    np.save(tmp_path / "bar.npy", mask.astype(float) / 255)
    a = Image(path=str(tmp_path / "bar.png")).target(current, rng)
    b = Image(path=str(tmp_path / "bar.npy")).target(current, rng)
    np.testing.assert_allclose(a.heights_m, b.heights_m)
    ys = np.nonzero(a.heights_m.sum(axis=0))[0]
    assert ys.min() > 12  # the bar is near the top (high y) of the workspace


def test_image_errors(tmp_path):
    with pytest.raises(ValueError, match="task.path"):
        Image(path=None)
    with pytest.raises(ValueError, match="no such file"):
        Image(path=str(tmp_path / "missing.png"))
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="cannot read"):
        Image(path=str(tmp_path / "junk.png"))
    (tmp_path / "x.txt").write_text("1")
    with pytest.raises(ValueError, match=r"\.png, \.npy"):
        Image(path=str(tmp_path / "x.txt"))
    np.save(tmp_path / "empty.npy", np.zeros((4, 4)))
    with pytest.raises(ValueError, match="empty"):
        Image(path=str(tmp_path / "empty.npy"))


def test_task_rejects_empty_current(grid, rng):
    with pytest.raises(ValueError, match="no material"):
        Gather().target(HeightMap(np.zeros(grid.shape), grid), rng)


def test_negative_sizes_rejected():
    with pytest.raises(ValueError, match="radius_m"):
        Gather(radius_m=-0.1)
    with pytest.raises(ValueError, match="size_m"):
        Letter(size_m=-1)
    with pytest.raises(ValueError, match="pile_radius_m"):
        InitialDistribution("blob1", pile_radius_m=-0.1)


def test_nominal_layouts_are_symmetric_and_refused_when_they_do_not_fit(current, rng):
    from sandsim.tasks import Gather, Separate, nominal_centres
    ext = current.grid.extent_m
    cx, cy = (ext[0] + ext[1]) / 2, (ext[2] + ext[3]) / 2
    g = Gather(nominal=True)
    g.target(current, rng)
    np.testing.assert_allclose(g.centres_m, [[cx, cy]])
    s2 = Separate(n=2, radius_m=0.065, nominal=True)
    t = s2.target(current, rng)
    np.testing.assert_allclose(s2.centres_m.mean(axis=0), [cx, cy])
    np.testing.assert_allclose(t.heights_m, t.heights_m[:, ::-1])    # mirror-symmetric about the centre
    c3 = nominal_centres(3, 0.055, ext, 0.02, 0.04, "task=sep3")
    np.testing.assert_allclose(np.linalg.norm(c3 - [cx, cy], axis=1), (ext[1] - ext[0]) / 4)
    with pytest.raises(ValueError, match="task.radius_m"):
        nominal_centres(4, 0.12, ext, 0.02, 0.04, "task=sep4")          # overlapping disks
    with pytest.raises(ValueError, match="does not fit"):
        nominal_centres(2, 0.12, ext, 0.02, 0.0, "task=sep2")          # off the table
    with pytest.raises(ValueError, match="task.nominal"):
        Separate(n=2, nominal="yes")
