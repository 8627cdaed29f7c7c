"""From depth images and point clouds to the 2 cm height map: one code path for simulated and real sensors.

Pipeline (after the elevation mapping of Fankhauser et al. 2014/2018, which the paper used):

1. :func:`depth_to_points`: back-project a depth image with the pinhole intrinsics ``K``
   (OpenCV convention: camera z forward, x right, y down): ``p = d * K^-1 [u + 1/2, v + 1/2, 1]^T``.
2. :func:`transform_points`: into the table frame with the extrinsics ``T_table_cam`` (4 x 4).
3. :class:`HeightMapFuser.update`: crop to the grid and to ``[z_min_m, z_max_m]``; bin per cell
   (mean height ``z_c`` and its variance from the points in the cell), after rejecting points further
   than ``outlier_m`` from their cell's median height (flying pixels at depth edges, a stray grain in
   the air); then fuse per cell with a 1-D Kalman update

       P^- = P + q,   K = P^- / (P^- + R_c),   h <- h + K (z_c - h),   P <- (1 - K) P^-

   with measurement variance ``R_c = sigma_point^2 / n_c + var_c`` (``n_c`` points in the cell) and
   process noise ``q`` (material moves between frames: a large ``q`` trusts the newest frame). A gate
   of ``gate_sigma`` standard deviations on ``(z_c - h)`` resets the cell to the measurement instead of
   averaging across a real change (a sweep moved material), as the elevation mapping does.

Heights are metres above the table top (z = 0); unobserved cells keep their last estimate (zero
before the first observation).
"""

from __future__ import annotations

import numpy as np

from tabletop.heightmap import Grid, HeightMap

__all__ = ["depth_to_points", "transform_points", "HeightMapFuser", "pinhole_intrinsics"]


def pinhole_intrinsics(width_px: int, height_px: int, fov_x_rad: float) -> np.ndarray:
    """``K`` of an ideal pinhole camera with square pixels and the principal point at the centre."""
    if width_px < 1 or height_px < 1 or not 0 < fov_x_rad < np.pi:
        raise ValueError("pinhole_intrinsics: need positive image size and 0 < fov_x_rad < pi")
    f = (width_px / 2) / np.tan(fov_x_rad / 2)
    return np.array([[f, 0.0, width_px / 2], [0.0, f, height_px / 2], [0.0, 0.0, 1.0]])


def depth_to_points(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Back-project a depth image ``(H, W)`` (metres along the optical axis; 0, NaN or inf = no
    return) into camera-frame points ``(N, 3)``."""
    depth = np.asarray(depth_m, dtype=float)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be an (H, W) image, got shape {depth.shape}")
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f"K must be 3 x 3 intrinsics, got shape {K.shape}")
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    d = depth[v, u]
    x = (u + 0.5 - K[0, 2]) / K[0, 0] * d
    y = (v + 0.5 - K[1, 2]) / K[1, 1] * d
    return np.stack([x, y, d], axis=1)


def transform_points(points_m: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply the homogeneous transform ``T`` (4 x 4) to points ``(N, 3)``."""
    p = np.asarray(points_m, dtype=float)
    T = np.asarray(T, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got shape {p.shape}")
    if T.shape != (4, 4):
        raise ValueError(f"T must be a 4 x 4 homogeneous transform, got shape {T.shape}")
    R, t = T[:3, :3], T[:3, 3]
    if (np.count_nonzero(R, axis=1) == 1).all() and np.all(t != 0) and np.isfinite(T).all() and np.isfinite(p).all():
        # Axis-aligned (the simulator's camera looks straight down): each coordinate is one product plus
        # the offset, exact whatever the order of the sum, so the same bits as the matrix product below,
        # without BLAS (in a process running Taichi's threads, OpenBLAS's threads made that product of a
        # 320 x 320 frame take 30-40 ms; this takes 2 ms). A zero product's sign is lost in the nonzero offset.
        out = np.empty((p.shape[0], 3))
        for j in range(3):
            k = int(np.flatnonzero(R[j])[0])
            np.multiply(p[:, k], R[j, k], out=out[:, j])
            out[:, j] += t[j]
        return out
    return p @ R.T + t


class HeightMapFuser:
    """Fuses successive point clouds (table frame) into a height map on ``grid``.

    Args:
        grid: the height-map grid (2 cm over the workspace).
        z_min_m, z_max_m: points outside this height band are cropped (table noise, arm, camera).
        min_points: a cell needs at least this many points in a frame to count as observed.
        point_sigma_m: standard deviation of one depth point's height, metres.
        process_sigma_m: per-frame standard deviation of real height change, metres.
        outlier_m: points further than this from their cell's median height are rejected
            (``None`` disables the test).
        gate_sigma: Mahalanobis gate; a measurement further out replaces the estimate.
    """

    def __init__(self, grid: Grid, z_min_m: float = -0.01, z_max_m: float = 0.5, min_points: int = 1,
                 point_sigma_m: float = 0.002, process_sigma_m: float = 0.001, outlier_m: float | None = 0.03,
                 gate_sigma: float = 3.0):
        if not z_max_m > z_min_m:
            raise ValueError(f"sensor z_max_m ({z_max_m}) must exceed z_min_m ({z_min_m})")
        if min_points < 1:
            raise ValueError(f"sensor min_points must be at least 1, got {min_points}")
        if point_sigma_m <= 0 or process_sigma_m < 0:
            raise ValueError("sensor point_sigma_m must be positive and process_sigma_m non-negative")
        if outlier_m is not None and outlier_m <= 0:
            raise ValueError(f"sensor outlier_m must be positive metres or null, got {outlier_m}")
        self.grid = grid
        self.z_min_m, self.z_max_m = float(z_min_m), float(z_max_m)
        self.min_points = int(min_points)
        self.point_var = float(point_sigma_m) ** 2
        self.process_var = float(process_sigma_m) ** 2
        self.outlier_m = outlier_m
        self.gate_sigma = float(gate_sigma)
        self.reset()

    def reset(self) -> None:
        self._h = np.zeros(self.grid.shape)
        self._var = np.full(self.grid.shape, np.inf)  # unobserved
        self.frames = 0

    def bin(self, points_table_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-cell ``(mean height, height variance, point count)`` of one frame after cropping and
        rejecting, in each cell, points further than ``outlier_m`` from the cell's median height."""
        p = np.asarray(points_table_m, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must be (N, 3) in the table frame, got shape {p.shape}")
        # one mask and one copy: the grid's (finite) rectangle already rejects NaN and infinite x, y
        keep = self.grid.contains(p[:, :2])
        z = p[:, 2]
        keep &= np.isfinite(z) & (z >= self.z_min_m) & (z <= self.z_max_m)
        p = p[keep]
        i, j = self.grid.cell_index(p[:, :2])
        flat = i * self.grid.shape[1] + j
        # heights are averaged as measured, below the table top included: clipping each point at the
        # table first would bias an empty cell by E[max(e, 0)] = sigma / sqrt(2 pi) (0.2 mm for 0.5 mm
        # depth noise, over the whole swept table). Only the fused estimate is clipped (heightmap()).
        z = p[:, 2]
        if self.outlier_m is not None and z.size:
            order = np.lexsort((z, flat))
            flat_s, z_s = flat[order], z[order]
            starts = np.flatnonzero(np.r_[True, flat_s[1:] != flat_s[:-1]])
            counts = np.diff(np.r_[starts, flat_s.size])
            med = 0.5 * (z_s[starts + (counts - 1) // 2] + z_s[starts + counts // 2])
            inlier = np.abs(z_s - np.repeat(med, counts)) <= self.outlier_m
            flat, z = flat_s[inlier], z_s[inlier]
        n = np.bincount(flat, minlength=self.grid.n_cells).astype(float)
        s1 = np.bincount(flat, weights=z, minlength=self.grid.n_cells)
        s2 = np.bincount(flat, weights=z * z, minlength=self.grid.n_cells)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(n > 0, s1 / np.maximum(n, 1), np.nan)
            var = np.where(n > 0, np.maximum(s2 / np.maximum(n, 1) - mean**2, 0.0), np.nan)
        return mean.reshape(self.grid.shape), var.reshape(self.grid.shape), n.reshape(self.grid.shape)

    def update(self, points_table_m: np.ndarray) -> HeightMap:
        """Fuse one frame of table-frame points; returns the fused height map."""
        mean, var, n = self.bin(points_table_m)
        observed = n >= self.min_points
        R = self.point_var / np.maximum(n, 1) + np.nan_to_num(var)
        prior_var = self._var + self.process_var
        fresh = observed & ~np.isfinite(prior_var)
        innov = mean - self._h
        with np.errstate(invalid="ignore"):
            far = innov**2 > self.gate_sigma**2 * (prior_var + R)
        gated = observed & np.isfinite(prior_var) & far
        reset = fresh | gated
        kalman = observed & ~reset
        with np.errstate(invalid="ignore"):
            gain = np.where(kalman, prior_var / (prior_var + R), 0.0)
        self._h = np.where(kalman, self._h + gain * np.nan_to_num(innov), self._h)
        self._var = np.where(kalman, (1 - gain) * prior_var, self._var)
        self._h = np.where(reset, mean, self._h)
        self._var = np.where(reset, R, self._var)
        self.frames += 1
        return self.heightmap()

    @property
    def observed(self) -> np.ndarray:
        """Cells observed at least once."""
        return np.isfinite(self._var)

    def heightmap(self) -> HeightMap:
        """The fused heights clipped at the table top. The clip acts on each cell's estimate (the mean of
        its ``n`` points), so an empty cell's bias is ``sigma / sqrt(2 pi n)`` rather than a point's
        ``sigma / sqrt(2 pi)``."""
        return HeightMap(np.clip(self._h, 0.0, None), self.grid)
