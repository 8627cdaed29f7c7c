"""A learned forward model of one sweep: a small network over the height map in the blade's frame.

The push model (:mod:`planners.push_model`) and the adaptive sweep model (:mod:`planners.sweep_model`)
predict where a sweep puts the material from a few physical rules. :class:`LearnedSweepModel` instead
predicts, for every cell near a sweep, the change of its height ``dh_i = h'_i - h_i`` with a multilayer
perceptron trained on simulated transitions of several materials (``python
benchmarks/headroom/train_model.py``, issue 25). Its input for cell ``i`` is what the blade meets there,
in the sweep's frame (``s`` along ``n_fw`` from ``X_start``, ``l`` across, length ``L``, width ``w``):

* the cell's height ``h_i``, ``s_i``, ``s_i - L``, ``l_i``, ``|l_i| - w/2`` and ``L``;
* the load the blade carries when it reaches ``s_i``: ``A(s_i) = (1/w) sum_{j in P, s_j < s_i} h_j a``
  (``a`` the cell area, ``P`` the swept patch), and the whole load ``A(L)``, both in m^2 (volume per
  metre of blade);
* whether the cell lies in ``P``, its distance to the nearest wall and the room left ahead of the
  end line to the wall along ``n_fw``;
* the height the push model predicts there (:func:`planners.push_model.push`), so the network learns
  what the paper's model misses;
* the heights of a ``5 x 5`` stencil of points spaced one cell apart in the sweep's frame around it
  (bilinear, zero beyond the walls).

Cells farther than :data:`MARGIN_M` from the patch (beside it or beyond its end) keep their height.
The prediction is clipped at zero and scaled to the observed volume, so volume is conserved exactly,
as the simulator conserves it. The weights are a small ``.npz`` (:data:`DEFAULT_WEIGHTS`); nothing
about the material enters: the network sees height maps and the sweep only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from threadpoolctl import ThreadpoolController

from planners.push_model import push
from planners.walls import wall_gaps_m
from tabletop.heightmap import HeightMap, Sweep

__all__ = ["LearnedSweepModel", "features", "region", "DEFAULT_WEIGHTS", "N_FEATURES", "MARGIN_M"]

#: the weights shipped with the project (rebuilt by benchmarks/headroom/train_model.py)
DEFAULT_WEIGHTS = Path(__file__).with_name("models") / "sweep_mlp.npz"
#: cells this far beside the patch or beyond its end (metres) are predicted; farther ones keep their height
MARGIN_M = 0.12
#: the stencil's offsets in cells along and across the sweep
STENCIL = np.arange(-2, 3)
N_FEATURES = 13 + STENCIL.size ** 2
#: features are scaled to order one: lengths in decimetres, heights in centimetres, loads in 10 cm^2
LENGTH_SCALE_M, HEIGHT_SCALE_M, LOAD_SCALE_M2 = 0.1, 0.01, 1e-3

_BLAS: ThreadpoolController | None = None


def _one_blas_thread():
    """A context in which numpy's BLAS runs on the calling thread only.

    The network's products are small (a few hundred rows by 64): on two threads OpenBLAS's workers
    spin after each one and take the cores from the simulator's kernels that follow. One thread gives
    the same values (no product is split along its inner dimension).
    """
    global _BLAS
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    return _BLAS.limit(limits=1, user_api="blas")


def region(heightmap: HeightMap, sweep: Sweep) -> np.ndarray:
    """Flat indices of the cells the model predicts: within :data:`MARGIN_M` of the patch, from a cell
    behind the start to :data:`MARGIN_M` beyond the end."""
    s, lat = sweep.patch_coordinates(heightmap.grid.centres_m())
    return _region(s, lat, sweep, heightmap.grid.resolution_m)


def _region(s: np.ndarray, lat: np.ndarray, sweep: Sweep, res: float) -> np.ndarray:
    """:func:`region` from the cells' along-sweep and lateral coordinates ``s``, ``lat`` (metres)."""
    return np.flatnonzero((s >= -res) & (s <= sweep.length_m + MARGIN_M) & (np.abs(lat) <= sweep.width_m / 2 + MARGIN_M))


def _bilinear(h: np.ndarray, grid, pts: np.ndarray) -> np.ndarray:
    """Heights at points ``(..., 2)`` (metres), bilinear between cell centres, zero beyond the grid."""
    res = grid.resolution_m
    u = (pts[..., 0] - grid.origin_m[0]) / res - 0.5
    v = (pts[..., 1] - grid.origin_m[1]) / res - 0.5
    pad = np.pad(h, 1)                      # a ring of zeros: beyond the walls nothing stands
    u = np.clip(u + 1, 0, pad.shape[0] - 1.000001)
    v = np.clip(v + 1, 0, pad.shape[1] - 1.000001)
    i, j = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - i, v - j
    return ((1 - fu) * (1 - fv) * pad[i, j] + fu * (1 - fv) * pad[i + 1, j]
            + (1 - fu) * fv * pad[i, j + 1] + fu * fv * pad[i + 1, j + 1])


def features(heightmap: HeightMap, sweep: Sweep, cells: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(cells, X)``: the predicted cells' flat indices and their ``(n, N_FEATURES)`` inputs (module
    docstring), scaled to order one."""
    grid = heightmap.grid
    h = heightmap.heights_m
    xy = grid.centres_m()
    s, lat = sweep.patch_coordinates(xy)
    L, w, res = sweep.length_m, sweep.width_m, grid.resolution_m
    cells = _region(s, lat, sweep, res) if cells is None else cells
    in_p = sweep.in_patch(xy)
    hf = h.ravel()
    order = np.flatnonzero(in_p)
    order = order[np.argsort(s[order], kind="stable")]
    cum = np.concatenate([[0.0], np.cumsum(hf[order])]) * res * res / w      # A(s) at the patch cells' s
    load = np.interp(s[cells], s[order], cum[:-1], left=0.0, right=cum[-1]) if order.size else np.zeros(cells.size)
    total = cum[-1]
    x0, x1, y0, y1 = grid.extent_m
    c = xy[cells]
    wall = wall_gaps_m(c, grid.extent_m)
    n, t = sweep.direction, sweep.normal
    with np.errstate(divide="ignore"):
        ahead = [(x1 - sweep.end_m[0]) / n[0] if n[0] > 0 else (x0 - sweep.end_m[0]) / n[0] if n[0] < 0 else np.inf,
                 (y1 - sweep.end_m[1]) / n[1] if n[1] > 0 else (y0 - sweep.end_m[1]) / n[1] if n[1] < 0 else np.inf]
    room = min(min(ahead), 1.0)
    ds, dl = np.meshgrid(STENCIL * res, STENCIL * res, indexing="ij")
    pts = c[:, None, :] + ds.ravel()[None, :, None] * n + dl.ravel()[None, :, None] * t
    stencil = _bilinear(h, grid, pts)
    pushed = push(heightmap, sweep).heights_m.ravel()[cells]
    S = LENGTH_SCALE_M
    X = np.column_stack([
        hf[cells] / HEIGHT_SCALE_M, s[cells] / S, (s[cells] - L) / S, lat[cells] / S,
        (np.abs(lat[cells]) - w / 2) / S, np.full(cells.size, L / S), load / LOAD_SCALE_M2,
        np.full(cells.size, total / LOAD_SCALE_M2), in_p[cells].astype(float), wall / S,
        np.full(cells.size, room / S), np.full(cells.size, w / S), pushed / HEIGHT_SCALE_M,
        stencil / HEIGHT_SCALE_M,
    ])
    return cells, X


class LearnedSweepModel:
    """Predicts the height map after a sweep with a trained MLP (module docstring).

    Args:
        weights: an ``.npz`` written by :meth:`save` (default :data:`DEFAULT_WEIGHTS`).
    """

    def __init__(self, weights: str | Path | dict | None = None):
        if isinstance(weights, dict):
            self.params = {k: np.asarray(v, dtype=float) for k, v in weights.items()}
        else:
            path = Path(DEFAULT_WEIGHTS if weights is None else weights)
            if not path.is_file():
                raise ValueError(f"learned sweep model: no weight file at {path} (build it with "
                                 "`python benchmarks/headroom/train_model.py`)")
            with np.load(path) as z:
                self.params = {k: np.asarray(z[k], dtype=float) for k in z.files}
        n_layers = sum(1 for k in self.params if k.startswith("W"))
        if n_layers < 1 or self.params["W0"].shape[0] != N_FEATURES:
            raise ValueError(f"learned sweep model: weights for {self.params['W0'].shape[0] if n_layers else 0} "
                             f"inputs, the features have {N_FEATURES}")
        self.n_layers = n_layers

    def forward(self, X: np.ndarray) -> np.ndarray:
        """The network's output for scaled inputs ``X`` (``(n, N_FEATURES)``): ``dh / HEIGHT_SCALE_M``."""
        p = self.params
        z = (X - p["mean"]) / p["std"]
        with _one_blas_thread():
            for k in range(self.n_layers):
                z = z @ p[f"W{k}"] + p[f"b{k}"]
                if k + 1 < self.n_layers:
                    z = np.tanh(z)
        return z[:, 0]

    def predict(self, heightmap: HeightMap, sweep: Sweep) -> HeightMap:
        """The predicted map after ``sweep``; volume conserved exactly."""
        if sweep.length_m <= 0 or heightmap.is_empty:
            return heightmap
        cells, X = features(heightmap, sweep)
        if cells.size == 0:
            return heightmap
        h = heightmap.heights_m.ravel().copy()
        total = h.sum()
        h[cells] = np.maximum(h[cells] + self.forward(X) * HEIGHT_SCALE_M, 0.0)
        return HeightMap((h * (total / h.sum())).reshape(heightmap.grid.shape), heightmap.grid)

    def save(self, path: str | Path) -> None:
        from tabletop.io import atomic_save_npz
        atomic_save_npz(Path(path), **{k: np.asarray(v, dtype=np.float32) for k, v in self.params.items()})
