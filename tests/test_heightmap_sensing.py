"""The shared value types and the point-cloud fusion."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap, Sweep
from tabletop.sensing import HeightMapFuser, depth_to_points, pinhole_intrinsics, transform_points


def test_grid_geometry(grid):
    assert grid.shape == (25, 25) and grid.n_cells == 625
    c = grid.centres_m()
    assert c.shape == (625, 2)
    np.testing.assert_allclose(c[0], [0.01, 0.01])
    np.testing.assert_allclose(c[1], [0.01, 0.03])  # C order: index i*ny + j
    np.testing.assert_allclose(c[-1], [0.49, 0.49])
    assert grid.extent_m == (0.0, 0.5, 0.0, 0.5)
    i, j = grid.cell_index(np.array([[0.011, 0.499], [-1, 2]]))
    assert list(i) == [0, 0] and list(j) == [24, 24]


@pytest.mark.parametrize("kw", [dict(shape=(0, 3), resolution_m=0.02), dict(shape=(3, 3), resolution_m=-0.02),
                                dict(shape=(3, 3), resolution_m=float("nan"))])
def test_grid_rejects_bad(kw):
    with pytest.raises(ValueError):
        Grid(**kw)


def test_workspace_must_divide():
    with pytest.raises(ValueError, match="whole number"):
        Grid.for_workspace((0.5, 0.5), 0.03)


def test_heightmap_validation(grid):
    with pytest.raises(ValueError, match="shape"):
        HeightMap(np.zeros((3, 3)), grid)
    with pytest.raises(ValueError, match="NaN"):
        HeightMap(np.full(grid.shape, np.nan), grid)
    with pytest.raises(ValueError, match="non-negative"):
        HeightMap(-np.ones(grid.shape), grid)
    h = HeightMap(np.ones(grid.shape) * 0.01, grid)
    assert h.volume_m3 == pytest.approx(0.01 * 0.25)
    assert h.normalised().sum() == pytest.approx(1.0)
    with pytest.raises(ValueError):
        h.heights_m[0, 0] = 1.0  # read-only


def test_sweep_patch():
    s = Sweep([0.1, 0.1], [0.3, 0.1])
    assert s.width_m == 0.07 and s.length_m == pytest.approx(0.2)
    pts = np.array([[0.2, 0.1], [0.2, 0.13], [0.2, 0.14], [0.05, 0.1], [0.31, 0.1]])
    assert list(s.in_patch(pts)) == [True, True, False, False, False]
    with pytest.raises(ValueError):
        Sweep([0, 0], [np.nan, 0])
    with pytest.raises(ValueError):
        Sweep([0, 0], [1, 0], width_m=0)


def _top_down_camera(height_m=0.8, px=160, fov_deg=45):
    K = pinhole_intrinsics(px, px, np.deg2rad(fov_deg))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera looks down (-z of the table)
    T[:3, 3] = [0.25, 0.25, height_m]
    return K, T


def _render_box(K, T, px, cam_h, box, box_h):
    """Ray-cast depth of a table with a box of height box_h over box=(x0,x1,y0,y1)."""
    v, u = np.mgrid[0:px, 0:px]
    rays = np.stack([(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    depth = np.full((px, px), cam_h)
    # points on the box top plane (depth = cam_h - box_h along z)
    d_top = cam_h - box_h
    pts = transform_points((rays * d_top).reshape(-1, 3), T)[:, :2].reshape(px, px, 2)
    inside = (pts[..., 0] >= box[0]) & (pts[..., 0] < box[1]) & (pts[..., 1] >= box[2]) & (pts[..., 1] < box[3])
    depth[inside] = d_top
    return depth


def test_fusion_recovers_a_box(grid):
    K, T = _top_down_camera()
    depth = _render_box(K, T, 160, 0.8, (0.1, 0.2, 0.3, 0.4), 0.05)
    fuser = HeightMapFuser(grid)
    hm = fuser.update(transform_points(depth_to_points(depth, K), T))
    assert fuser.observed.all()
    expect = np.zeros(grid.shape)
    expect[5:10, 15:20] = 0.05
    np.testing.assert_allclose(hm.heights_m, expect, atol=1e-9)


def test_fusion_averages_noise_and_follows_change(grid):
    K, T = _top_down_camera()
    rng = np.random.default_rng(0)
    flat = np.full((160, 160), 0.8 - 0.02)
    fuser = HeightMapFuser(grid, point_sigma_m=0.003)
    errs = []
    for _ in range(5):
        noisy = flat + rng.normal(0, 0.003, flat.shape)
        hm = fuser.update(transform_points(depth_to_points(noisy, K), T))
        errs.append(np.abs(hm.heights_m - 0.02).max())
    assert errs[-1] < errs[0] and errs[-1] < 0.002
    # material removed: the gate resets the cells at once rather than averaging
    empty = np.full((160, 160), 0.8)
    hm = fuser.update(transform_points(depth_to_points(empty, K), T))
    assert hm.heights_m.max() < 1e-9


def test_fusion_of_an_empty_noisy_table_is_unbiased(grid):
    # 0.5 mm depth noise over an empty table: clipping each point at the table before averaging read
    # sigma / sqrt(2 pi) = 0.2 mm of phantom material in every cell; clipping the cell's mean leaves
    # sigma / sqrt(2 pi n) with n = 41 points per cell here (0.031 mm)
    K, T = _top_down_camera()
    rng = np.random.default_rng(1)
    sigma = 0.0005
    noisy = np.full((160, 160), 0.8) + rng.normal(0, sigma, (160, 160))
    hm = HeightMapFuser(grid).update(transform_points(depth_to_points(noisy, K), T))
    n = 160 * 160 / grid.n_cells
    assert hm.heights_m.mean() < 2 * sigma / np.sqrt(2 * np.pi * n)
    assert hm.heights_m.mean() < 0.25 * sigma / np.sqrt(2 * np.pi)
    # a covered cell is not biased either way: a 10 mm layer reads 10 mm within the noise of a mean
    layer = np.full((160, 160), 0.8 - 0.01) + rng.normal(0, sigma, (160, 160))
    hm = HeightMapFuser(grid).update(transform_points(depth_to_points(layer, K), T))
    assert abs(hm.heights_m.mean() - 0.01) < 3 * sigma / np.sqrt(160 * 160)


def test_fusion_rejects_flying_pixels_and_crops(grid):
    K, T = _top_down_camera()
    depth = np.full((160, 160), 0.8)
    depth[80, 80] = 0.5  # one flying pixel 0.3 m above the table
    depth[0, 0] = np.nan
    fuser = HeightMapFuser(grid, z_max_m=0.5)
    pts = transform_points(depth_to_points(depth, K), T)
    pts = np.vstack([pts, [[0.25, 0.25, 2.0], [5.0, 5.0, 0.0]]])  # above the band, off the grid
    hm = fuser.update(pts)
    assert hm.heights_m.max() < 1e-9


def test_fusion_bad_input(grid):
    with pytest.raises(ValueError, match="z_max_m"):
        HeightMapFuser(grid, z_min_m=0.2, z_max_m=0.1)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        HeightMapFuser(grid).update(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="depth_m"):
        depth_to_points(np.zeros(5), np.eye(3))


def test_transform_points_is_the_matrix_product_bit_for_bit():
    """``transform_points`` gives the bits of ``p @ R.T + t``, the form every recorded run used: on
    axis-aligned transforms (the simulator's camera; computed without BLAS), with zeros and negative
    zeros among the points, and on general ones."""
    import itertools

    from sandsim.world.sim.camera import DepthCamera

    rng = np.random.default_rng(3)
    perms = list(itertools.permutations(range(3)))
    transforms = [DepthCamera().T_table_cam, DepthCamera((0.5, 1.0), height_m=1.2).T_table_cam]
    for k in range(60):
        T = np.eye(4)
        if k % 3 == 0:
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            T[:3, :3] = q if k % 2 else rng.normal(size=(3, 3))
        else:
            for row, col in enumerate(perms[k % 6]):
                T[row, col] = rng.choice([-1.0, 1.0]) * (1.0 if k % 2 else 10 ** rng.uniform(-2, 2))
        T[:3, 3] = rng.normal(size=3)
        if k % 7 == 0:
            T[1, 3] = 0.0
        transforms.append(T)
    for k, T in enumerate(transforms):
        n = int(rng.integers(1, 30000))
        p = rng.normal(size=(n, 3)) * 0.3
        p[rng.integers(n, size=n // 5)] = 0.0 if k % 2 else -0.0
        if k % 3 == 1:
            p = np.asfortranarray(p)
        elif k % 3 == 2:
            p = np.repeat(p, 2, axis=1)[:, ::2]
        got = transform_points(p, T)
        assert got.tobytes() == (p @ T[:3, :3].T + T[:3, 3]).tobytes() and got.flags.c_contiguous


def test_binning_drops_non_finite_and_outside_points_as_before(grid):
    """``bin`` keeps exactly the finite points inside the grid and the height band (one mask): the
    same cells, counts, means and variances as filtering the non-finite rows first."""
    rng = np.random.default_rng(5)
    p = np.column_stack([rng.uniform(-0.1, 0.6, 20000), rng.uniform(-0.1, 0.6, 20000), rng.normal(0.01, 0.01, 20000)])
    idx = rng.choice(len(p), 400, replace=False)
    p[idx[:100], 0] = np.nan
    p[idx[100:200], 1] = np.inf
    p[idx[200:300], 2] = -np.inf
    p[idx[300:], 2] = np.nan
    for kw in ({"outlier_m": None}, {"outlier_m": 0.01}, {"z_min_m": -np.inf, "z_max_m": np.inf, "outlier_m": None}):
        f = HeightMapFuser(grid, **kw)
        mean, var, n = f.bin(p)
        q = p[np.all(np.isfinite(p), axis=1)]
        q = q[grid.contains(q[:, :2]) & (q[:, 2] >= f.z_min_m) & (q[:, 2] <= f.z_max_m)]
        for got, ref in zip((mean, var, n), f.bin(q)):  # the rows filtered out beforehand
            assert got.tobytes() == ref.tobytes()
        assert n.sum() == len(q) if kw["outlier_m"] is None else 0 < n.sum() <= len(q)
        assert np.all(np.isfinite(var[n > 0]))
