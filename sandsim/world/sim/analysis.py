"""Measurements on simulated piles: angle of repose, runout, overlap, volume (used by the tests
and by ``python -m sandsim.validate``)."""

from __future__ import annotations

import numpy as np

__all__ = ["angle_of_repose_deg", "runout_radius_m", "fit_power_law"]


def angle_of_repose_deg(heights_m: np.ndarray, resolution_m: float, origin_m=(0.0, 0.0), centre_m=None,
                        top_fraction: float = 0.2, toe_fraction: float = 0.15) -> float:
    """Slope angle of a conical pile from its height map (degrees).

    The cells of the flank, those with ``toe_fraction * h_max < h < (1 - top_fraction) * h_max``
    (leaving out the rounded top and the toe), are regressed as ``h = a + b * rho`` on their
    radial distance ``rho`` from the pile's centre (default: the height-weighted centroid); the
    angle is ``atan(-b)``.
    """
    h = np.asarray(heights_m, dtype=float)
    nx, ny = h.shape
    xs = origin_m[0] + (np.arange(nx) + 0.5) * resolution_m
    ys = origin_m[1] + (np.arange(ny) + 0.5) * resolution_m
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    if centre_m is None:
        w = h.sum()
        if not w > 0:
            raise ValueError("angle_of_repose_deg: the height map is empty")
        centre_m = ((gx * h).sum() / w, (gy * h).sum() / w)
    rho = np.hypot(gx - centre_m[0], gy - centre_m[1])
    hmax = h.max()
    sel = (h > toe_fraction * hmax) & (h < (1 - top_fraction) * hmax)
    if sel.sum() < 5:
        raise ValueError("angle_of_repose_deg: too few flank cells to fit a slope")
    b = np.polyfit(rho[sel], h[sel], 1)[0]
    return float(np.degrees(np.arctan(-b)))


def runout_radius_m(positions_m: np.ndarray, centre_m, quantile: float = 0.99) -> float:
    """Radius (m) around ``centre_m`` holding ``quantile`` of the particles: the deposit's runout,
    robust to a few grains that bounced away."""
    p = np.asarray(positions_m)
    rho = np.hypot(p[:, 0] - centre_m[0], p[:, 1] - centre_m[1])
    return float(np.quantile(rho, quantile))


def fit_power_law(a: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares fit ``y = c * a^e`` in log-log; returns ``(c, e)``."""
    e, logc = np.polyfit(np.log(np.asarray(a, float)), np.log(np.asarray(y, float)), 1)
    return float(np.exp(logc)), float(e)
