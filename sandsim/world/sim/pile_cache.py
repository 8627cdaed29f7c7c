"""A content-addressed cache of settled initial piles: settle once per pile, not once per episode.

Resetting an episode lays out its initial distribution as particles and lets them settle for up to
``initial_settle_s`` of simulated time (4 s, some 1 900 substeps: most of a short episode's wall
time). Every episode of a study that shares a material, an initial distribution, a seed and a
volume settles the same pile; so does every planner compared on it. The settled solver state
(:meth:`sandsim.world.sim.solver.GranularSolver.state`) is stored under the SHA-256 of everything that
determines it:

* the spawned particle positions themselves (which encode the initial distribution, its seed, the
  volume, the workspace and the particle radius),
* the material's parameter vector and the solver's settings (:class:`SolverParams`), the domain
  box and walls, the settle time and rest speed,
* the solver's code: the source of :mod:`sandsim.world.sim.kernels`, :mod:`sandsim.world.sim.solver` and this
  module, Taichi's version and the architecture (a changed kernel never reads an old pile).

A restored pile continues bit for bit as the freshly settled one (tested), so an episode's
results do not depend on whether the cache was warm.

Location: ``backend.pile_cache_dir`` if set, else ``$SANDSIM_CACHE_DIR/piles``, else
``~/.cache/sandsim/piles``. ``backend.pile_cache=false`` switches it off. Entries are written
atomically (a temporary file and a rename), so multirun workers and cluster jobs share one folder
safely; a damaged or unreadable entry counts as a miss and is settled again. About 2 MB per 10 000
grains; delete the folder to reclaim the space.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import logging
import os
from pathlib import Path

import numpy as np

__all__ = ["PileCache", "default_dir", "code_version"]

log = logging.getLogger("sandsim.world.sim")

#: bumped when the stored format changes
FORMAT = 1


def default_dir() -> Path:
    """``$SANDSIM_CACHE_DIR/piles`` or ``~/.cache/sandsim/piles``."""
    root = os.environ.get("SANDSIM_CACHE_DIR")
    return Path(root).expanduser() / "piles" if root else Path.home() / ".cache" / "sandsim" / "piles"


_CODE: dict = {}


def code_version(arch: str) -> str:
    """A hash of the solver's source, Taichi's version and the architecture."""
    if arch not in _CODE:
        import taichi as ti

        from sandsim.world.sim import kernels, solver

        h = hashlib.sha256(f"format {FORMAT} taichi {ti.__version__} arch {arch}".encode())
        for mod in (kernels, solver):
            h.update(Path(mod.__file__).read_bytes())
        h.update(Path(__file__).read_bytes())
        _CODE[arch] = h.hexdigest()
    return _CODE[arch]


class PileCache:
    """Settled piles on disk, keyed by content (see the module docstring).

    Args:
        folder: where the entries live (``None``: :func:`default_dir`).
    """

    def __init__(self, folder=None):
        self.folder = Path(folder).expanduser() if folder else default_dir()
        self.hits = 0
        self.misses = 0

    def key(self, scene, positions_m: np.ndarray, settle_s: float, speed_mps: float, arch: str) -> str:
        """The entry's name for settling ``positions_m`` in ``scene`` for at most ``settle_s``."""
        solver = scene.solver
        h = hashlib.sha256(code_version(arch).encode())
        h.update(np.ascontiguousarray(positions_m, np.float32).tobytes())
        h.update(np.asarray(solver.material_vector, np.float32).tobytes())
        h.update(repr(sorted(dataclasses.asdict(solver.params).items())).encode())
        h.update(repr((solver.bounds_m, solver.walls, float(settle_s), float(speed_mps))).encode())
        return h.hexdigest()[:32]

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def load(self, key: str) -> tuple[dict, dict] | None:
        """``(solver state, settle info)`` of entry ``key``, or ``None`` (missing or unreadable)."""
        p = self.path(key)
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            self.misses += 1
            return None
        except Exception as exc:  # noqa: BLE001 - a damaged entry is settled again, never trusted
            log.warning("pile cache: ignoring unreadable %s (%s)", p, exc)
            self.misses += 1
            return None
        info = {k[5:]: data.pop(k).item() for k in list(data) if k.startswith("info_")}
        self.hits += 1
        return data, info

    def store(self, key: str, state: dict, info: dict) -> None:
        """Write an entry atomically (a failure to write only logs: the cache is an optimisation)."""
        from tabletop.io import atomic_write_bytes

        buf = io.BytesIO()
        np.savez_compressed(buf, **state, **{f"info_{k}": np.asarray(v) for k, v in info.items()})
        try:
            atomic_write_bytes(self.path(key), buf.getvalue())
        except OSError as exc:
            log.warning("pile cache: could not write %s (%s)", self.path(key), exc)
