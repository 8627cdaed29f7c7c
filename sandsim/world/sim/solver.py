"""The granular PBD solver: one ``@ti.data_oriented`` class that owns its Taichi arrays.

One substep of ``dt`` (Macklin et al. 2014, Alg. 1, with the granular extensions of Sec. 7.1):

1. predict ``v += dt g``, ``x* = x + dt v`` (sleeping particles stay);
2. rebuild the neighbour list if some particle moved more than half the skin since the last
   build or a grain woke (counting sort by cell over the occupied box; each list sorted nearest
   first; the snapshot of the sleeping particles refreshed);
3. pre-stabilisation: contacts solved on ``x``, the correction applied to ``x`` and ``x*``;
4. ``iterations`` contact iterations on ``x*`` with shock-propagation mass scaling, the spatula
   (a hard kinematic constraint), then walls and table;
5. one friction pass (static/kinetic, eqs. 23-24) using each contact's summed penetration, then
   ``overlap_passes`` passes that remove the part of any overlap beyond 1 % of d (positional,
   no velocity; with 2 passes single pairs slept 2.0-2.1 % of d overlapped);
6. ``v = (x* - x) / dt`` with a speed clamp on contact-induced speed-up; commit; sleeping
   (by displacement over a window) and waking.

Steps 2-6 and the next substep's step 1 are one kernel launch (:func:`kernels.substep`): from
Python a Taichi launch costs ~0.2 ms and every parallel loop ~50 us to dispatch on the CPU backend,
which made a substep of a few hundred awake grains cost ~3 ms. On the CPU the loops run serially
when one thread is used or fewer than :attr:`GranularSolver.PARALLEL_MIN_ACTIVE` grains are awake.

Every pass is a Jacobi pass over particles: neighbours are read from a snapshot taken before the
pass and each particle writes only itself, so a run does not depend on the number of threads
(bit-identical serial and on 2 threads, tested) nor on the particle order. Within a particle its
contacts are applied one after the other (nearest first), which converges like Gauss-Seidel for
the particle itself. Macklin's averaged Jacobi (corrections summed from one start position and
divided by the contact count, with SOR) was measured and rejected: with averaging (omega 1.5) a
4000-grain pile still crept at 0.3 m/s after 6 s; summed without averaging, 645 grains jittered
in place at 0.05 m/s (see the README's simulator section for the measurements of this solver).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sandsim.world.sim import kernels as K
from sandsim.world.sim.materials import Material
from sandsim.world.sim.runtime import cpu_threads, current_arch, ensure_taichi

__all__ = ["SolverParams", "GranularSolver", "SimulationError"]

#: Cells the neighbour grid may have; the grid spans the occupied box only.
MAX_GRID_CELLS = K.MAX_GRID_CELLS


def z_max_of(bounds_m) -> float:
    return float(bounds_m[4])


class SimulationError(RuntimeError):
    """The simulation blew up (non-finite values, particles escaping the domain)."""


@dataclass
class SolverParams:
    """Time stepping and solver settings (``conf/backend/sim.yaml``).

    Attributes:
        substep_hz: substeps per simulated second (dt = 1 / substep_hz).
        iterations: contact iterations (Jacobi passes) per substep.
        prestab_iterations: pre-stabilisation iterations per substep.
        skin_radii: neighbour-search margin, in particle radii.
        speed_cap_mps: contact corrections may not speed a particle beyond ``max(v_pred, cap)``.
        damping_per_s: extra velocity damping rate of particles in contact (1/s; 0 by default:
            PBD's inelastic contacts and friction dissipate enough, and 3/s shortened column
            collapses by a fifth).
        sleep_speed_mps: a particle whose mean speed over ``sleep_substeps`` substeps stays below
            this (it stays within ``sleep_speed_mps * sleep_substeps * dt`` of an anchor) sleeps.
        sleep_substeps: the length of that window, in substeps.
        wake_speed_mps: a sleeping particle wakes when a touching neighbour is faster.
        tool_wake_m: nothing sleeps within this distance of the active spatula.
        gravity_mps2: gravitational acceleration (along -z).
        max_correction_radii: the time-step check: ``max(speed cap, free-fall speed) * dt`` must
            stay below this many radii (see :meth:`GranularSolver.check_time_step`).
        overlap_tolerance_d: overlaps beyond this fraction of d are removed after friction.
        overlap_passes: Jacobi passes of that bound per substep.
        sleeping: enable sleeping.
    """

    substep_hz: float = 480.0
    iterations: int = 4
    prestab_iterations: int = 1
    skin_radii: float = 0.5
    speed_cap_mps: float = 1.0
    damping_per_s: float = 0.0
    sleep_speed_mps: float = 3e-3
    sleep_substeps: int = 24
    wake_speed_mps: float = 0.05
    tool_wake_m: float = 0.02
    gravity_mps2: float = 9.81
    max_correction_radii: float = 1.0
    overlap_tolerance_d: float = 0.01
    overlap_passes: int = 3
    sleeping: bool = True

    @property
    def dt_s(self) -> float:
        return 1.0 / self.substep_hz

    def validate(self) -> None:
        if not self.substep_hz > 0:
            raise ValueError(f"backend.substep_hz={self.substep_hz!r} must be positive (substeps per second)")
        if int(self.iterations) < 1:
            raise ValueError(f"backend.iterations={self.iterations!r} must be at least 1")
        if int(self.overlap_passes) < 0:
            raise ValueError("backend.overlap_passes must be non-negative")
        if int(self.prestab_iterations) < 0:
            raise ValueError("backend.prestab_iterations must be non-negative")
        if not self.skin_radii > 0:
            raise ValueError("backend.skin_radii must be positive")
        for key in ("speed_cap_mps", "sleep_speed_mps", "wake_speed_mps", "gravity_mps2"):
            if not getattr(self, key) > 0:
                raise ValueError(f"backend.{key} must be positive")
        if self.damping_per_s < 0:
            raise ValueError("backend.damping_per_s must be non-negative")


class GranularSolver:
    """Particles, neighbour grid and the PBD substep.

    Construct, then :meth:`build` (allocates the Taichi arrays; ``ti.init`` on first use).

    Args:
        material: the :class:`Material` (radius, friction, shock propagation).
        params: :class:`SolverParams`.
        bounds_m: ``(x0, x1, y0, y1, z_max)`` of the domain: the walls when ``walls`` is true and
            the box outside which a particle counts as escaped (a blow-up).
        walls: vertical walls along the domain's sides keep material inside.
        arch: Taichi architecture (``cpu``, ``cuda``, ``vulkan``, ``auto``).
    """

    def __init__(self, material: Material, params: SolverParams | None = None,
                 bounds_m=(0.0, 0.5, 0.0, 0.5, 1.0), walls: bool = True, arch: str = "cpu"):
        self.material = material
        self.params = params or SolverParams()
        self.params.validate()
        self.bounds_m = tuple(float(b) for b in bounds_m)
        self.walls = bool(walls)
        self.arch = arch
        self.n = 0
        self.time_s = 0.0
        self.substeps = 0
        self.rebuilds = 0
        self.max_neighbours = 0
        self.launches = 0     # solver kernel launches (substep, substeps, predict, rebuild)
        self.kernel_s = 0.0   # wall time in them, launch overhead included (s)
        self._built = False
        self._force_rebuild = True
        self._last_out = np.zeros(8, dtype=np.float32)
        self._prm = np.zeros(64, dtype=np.float32)
        self._S = self._prm[16:32]
        self._T = self._prm[32:48]
        self._prm_dirty = True
        self._tool_pose = None
        self._predicted = None  # (dt, g, sleep steps) of a prediction made at the end of the last substep
        self._moved = 0.0
        self.check_time_step()

    # ------------------------------------------------------------------------------------------
    def check_time_step(self) -> None:
        """Reject a substep too long for the particle size: within one substep no particle may
        move more than ``max_correction_radii`` radii at the speed cap (contacts are found with a
        skin of ``skin_radii`` radii and a grain must not tunnel through a neighbour)."""
        r = self.material.radius_m
        dt = self.params.dt_s
        step = self.params.speed_cap_mps * dt
        limit = self.params.max_correction_radii * r
        if step > limit:
            hz = self.params.speed_cap_mps / limit
            raise ValueError(
                f"backend.substep_hz={self.params.substep_hz:g}: the time step {dt * 1e3:.2f} ms is too large for "
                f"{r * 1e3:.2f} mm particles (a particle at the {self.params.speed_cap_mps:g} m/s speed cap moves "
                f"{step * 1e3:.2f} mm > {limit * 1e3:.2f} mm per substep); use substep_hz >= {math.ceil(hz)}")

    def build(self, capacity: int) -> "GranularSolver":
        """Allocate arrays for up to ``capacity`` particles."""
        import taichi as ti

        ensure_taichi(self.arch)
        c = int(capacity)
        if c < 1:
            raise ValueError("GranularSolver.build: capacity must be at least one particle")
        self.capacity = c
        v3 = ti.math.vec3
        self.x, self.p, self.v, self.xb, self.xa = (ti.ndarray(v3, c) for _ in range(5))
        self.x2, self.p2, self.v2, self.xa2 = (ti.ndarray(v3, c) for _ in range(4))
        self.cnt, self.pid, self.flag, self.cid, self.perm, self.nnb, self.cnt2, self.pid2 = (
            ti.ndarray(ti.i32, c) for _ in range(8))
        self.order, self.act = (ti.ndarray(ti.i32, c) for _ in range(2))
        self.na = 0
        self.nb = ti.ndarray(ti.i32, (c, K.MAX_NEIGHBOURS))
        self.lam = ti.ndarray(ti.f32, (c, K.MAX_NEIGHBOURS))
        self.wsh = ti.ndarray(ti.f32, (c, K.MAX_NEIGHBOURS))
        self.lams = ti.ndarray(ti.f32, (c, K.N_SHAPES))
        self.out = ti.ndarray(ti.f32, 8)
        self.prm = ti.ndarray(ti.f32, 64)
        self.cell_count, self.cell_start, self.cell_cursor = (ti.ndarray(ti.i32, MAX_GRID_CELLS) for _ in range(3))
        self.gout = ti.ndarray(ti.f32, 8)
        self._res = np.zeros(16, dtype=np.float32)  # substep results; a device array off the CPU
        self.res = ti.ndarray(ti.f32, 16)
        self.bsum = ti.ndarray(ti.i32, max(c, MAX_GRID_CELLS) // K.SCAN_BLOCK + 1)  # block sums of the parallel scans
        self._predicted = None
        self.nnb.fill(0)
        self.lam.fill(0.0)
        self.lams.fill(0.0)
        self._built = True
        self._update_shape_vectors()
        return self

    # ------------------------------------------------------------------------------------------
    @property
    def material_vector(self) -> np.ndarray:
        m = self.material
        return np.array([m.radius_m, 2 * m.radius_m, m.shock_k, m.mu_static, m.mu_kinetic, m.ground_mu_static,
                         m.ground_mu_kinetic, m.tool_mu_static, m.tool_mu_kinetic, m.wall_mu_static,
                         m.wall_mu_kinetic, self.params.overlap_tolerance_d, self.params.wake_speed_mps, 0, 0, 0],
                        dtype=np.float32)

    def _update_shape_vectors(self) -> None:
        x0, x1, y0, y1, _ = self.bounds_m
        self._S[0:5] = (x0, x1, y0, y1, 1.0 if self.walls else 0.0)
        self._T[8] = self.params.tool_wake_m
        self._prm[0:16] = self.material_vector
        margin = 0.01 + 2 * self.material.radius_m
        self._prm[48:54] = (x0 - margin, y0 - margin, -margin, x1 + margin, y1 + margin, z_max_of(self.bounds_m) + margin)
        self._prm[54] = 1e30
        self._prm_dirty = True

    def set_friction_scale(self, scale: float = 1.0) -> None:
        """Scale every friction coefficient (0: frictionless, e.g. to pack a column densely
        before a test; 1: the material's values)."""
        self._prm[3:11] = self.material_vector[3:11] * float(scale)
        self._prm_dirty = True

    def set_speed_limit(self, speed_mps: float | None = None) -> None:
        """An absolute speed limit (m/s) for gentle preparation of packings (``None``: none)."""
        self._prm[54] = 1e30 if speed_mps is None else float(speed_mps)
        self._prm_dirty = True

    def set_tool(self, pose=None, prev_pose=None, half_thickness_m=0.0025, half_width_m=0.035, height_m=0.1):
        """Place the kinematic spatula: ``pose = (x, y, z_bottom, yaw_rad)`` of its bottom-edge
        centre now and ``prev_pose`` at the start of the substep (``None``: removed)."""
        self._prm_dirty = True
        if pose is None:
            self._S[5] = 0.0
            return
        self._S[5] = 1.0
        self._T[0:3] = (half_thickness_m, half_width_m, height_m)
        self._set_tool_row(self.tool_rows([prev_pose if prev_pose is not None else pose, pose], half_width_m)[0])

    def set_cylinder(self, centre_m=None, radius_m=0.0, bottom_z_m=0.0):
        """A vertical tube (for lifted-cylinder piles) holding particles above ``bottom_z_m``."""
        self._prm_dirty = True
        if self._built and self.n:
            self.wake_all()  # a moved or removed container changes every grain's support
        if centre_m is None:
            self._T[3] = 0.0
            return
        self._T[3:8] = (1.0, centre_m[0], centre_m[1], radius_m, bottom_z_m)

    # ------------------------------------------------------------------------------------------
    def set_particles(self, positions_m: np.ndarray, velocities_mps: np.ndarray | None = None) -> None:
        """Replace all particles (``(N, 3)`` metres; velocities default to zero); all awake."""
        pos = np.ascontiguousarray(positions_m, dtype=np.float32)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions_m must be (N, 3) metres, got shape {pos.shape}")
        n = len(pos)
        if n > self.capacity:
            raise ValueError(f"{n} particles exceed the solver's capacity of {self.capacity}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions_m contains non-finite values")
        vel = np.zeros_like(pos) if velocities_mps is None else np.ascontiguousarray(velocities_mps, np.float32)
        full = np.zeros((self.capacity, 3), np.float32)
        full[:n] = pos
        self.x.from_numpy(full)
        self.p.from_numpy(full)
        self.p2.from_numpy(full)  # the iteration snapshot: sleeping particles keep their place in it
        self.xa.from_numpy(full)  # sleeping anchors
        full[:n] = vel
        self.v.from_numpy(full)
        ids = np.zeros(self.capacity, np.int32)
        ids[:n] = np.arange(n, dtype=np.int32)
        self.pid.from_numpy(ids)
        self.cnt.fill(0)
        self.flag.fill(0)
        self.lam.fill(0.0)
        self.lams.fill(0.0)
        self.n = n
        self._force_rebuild = True
        self._predicted = None
        self.rebuild()

    #: the host's scalars that :meth:`state` saves
    STATE_SCALARS = ("n", "na", "time_s", "substeps", "rebuilds", "max_neighbours", "_force_rebuild", "_moved")

    def state(self) -> dict:
        """Everything a later substep reads, as NumPy arrays (one launch of
        :func:`kernels.export_state`): rows ``0:n`` of positions, predicted positions, velocities,
        positions at the last list build, sleep anchors and the passes' snapshot (``fv``), sleep
        counters, spawn indices, contact flags, list lengths and the active list (``iv``), the
        neighbour lists with their penetration sums and shares (only the ``max(nnb)`` columns a
        list can fill) and the shapes' penetration sums; the parameter vector, the last substep's
        results and the host's counters. Left out are the arrays every reader finds rewritten
        first: the rebuild's scatter and sort buffers, the overlap passes' marks, the grid's cell
        arrays. :meth:`restore` on a solver of the same material, settings and domain continues
        bit for bit as this one would (tested)."""
        n = self.n
        width = 1
        if n:
            width = max(1, int(self.nnb.to_numpy()[:n].max()))
        out = {"fv": np.zeros((n, 6, 3), np.float32), "iv": np.zeros((n, 5), np.int32),
               "nb": np.zeros((n, width), np.int32), "lam": np.zeros((n, width), np.float32),
               "wsh": np.zeros((n, width), np.float32), "lams": np.zeros((n, K.N_SHAPES), np.float32)}
        if n:
            self._copy_state(out, n, width, 1)
        out["prm"] = self._prm.copy()
        out["last_out"] = np.asarray(self._last_out, np.float32).copy()
        for name in self.STATE_SCALARS:
            out[name] = np.asarray(getattr(self, name))
        pred = self._predicted
        out["predicted"] = np.asarray(pred if pred is not None else (np.nan, np.nan, -1), np.float64)
        return out

    def _copy_state(self, arrays: dict, n: int, width: int, to_arrays: int) -> None:
        K.export_state(self.x, self.p, self.v, self.xb, self.xa, self.p2, self.cnt, self.pid, self.flag, self.nnb,
                       self.act, self.nb, self.lam, self.wsh, self.lams, arrays["fv"], arrays["iv"], arrays["nb"],
                       arrays["lam"], arrays["wsh"], arrays["lams"], n, width, to_arrays)

    def restore(self, state: dict) -> None:
        """Put this solver into a :meth:`state` (arrays are allocated for its particle count when
        the solver has fewer)."""
        n = int(state["n"])
        if not self._built or self.capacity < n:
            self.build(max(n, 1))
        if n:
            arrays = {k: np.ascontiguousarray(state[k]) for k in ("fv", "iv", "nb", "lam", "wsh", "lams")}
            self._copy_state(arrays, n, arrays["nb"].shape[1], 0)
        self._prm[:] = state["prm"]
        self._prm_dirty = True
        self._last_out = np.asarray(state["last_out"], np.float32).copy()
        types = {"n": int, "na": int, "time_s": float, "substeps": int, "rebuilds": int, "max_neighbours": int,
                 "_force_rebuild": bool, "_moved": float}
        for name in self.STATE_SCALARS:
            setattr(self, name, types[name](np.asarray(state[name]).item()))
        pred = np.asarray(state["predicted"], np.float64)
        self._predicted = None if pred[2] < 0 else (float(pred[0]), float(pred[1]), int(pred[2]))

    # The readers below return row ``i`` for the ``i``-th particle given to :meth:`set_particles`
    # (``spawn_order=True``, the default): rebuilds re-sort the arrays by cell every
    # :attr:`RESORT_EVERY` rebuilds, and ``pid`` maps the solver's rows back. ``spawn_order=False``
    # gives the solver's own rows, the order of the neighbour lists ``nb`` (tests, order-free sums).
    def _read(self, arr, spawn_order: bool) -> np.ndarray:
        a = arr.to_numpy()[: self.n]
        if not spawn_order:
            return a
        out = np.empty_like(a)
        out[self.pid.to_numpy()[: self.n]] = a
        return out

    def positions(self, spawn_order: bool = True) -> np.ndarray:
        """Committed positions ``(N, 3)``, metres, in the order the particles were set in (or the
        solver's current order with ``spawn_order=False``)."""
        return self._read(self.x, spawn_order)

    def velocities(self, spawn_order: bool = True) -> np.ndarray:
        """Velocities ``(N, 3)``, m/s, in the order the particles were set in (see :meth:`positions`)."""
        return self._read(self.v, spawn_order)

    def asleep(self, spawn_order: bool = True) -> np.ndarray:
        """``(N,)`` booleans, true for a sleeping particle (order as in :meth:`positions`)."""
        return self._read(self.cnt, spawn_order) >= self.params.sleep_substeps

    def wake_all(self) -> None:
        K.set_sleep(self.cnt, self.n, 0)
        self._force_rebuild = True
        self._predicted = None

    # ------------------------------------------------------------------------------------------
    #: physically reorder the particle arrays every this many rebuilds
    RESORT_EVERY = 16

    def rebuild(self, everyone: bool = False, resort: bool = False) -> None:
        """Sort particles by cell over the occupied box and rebuild the neighbour lists of the
        awake particles (``everyone``: of all), the active list in cell order (bottom first);
        see :func:`sandsim.world.sim.kernels._rebuild`. One launch."""
        if self.n == 0:
            return
        light, ser, par = self._loop_modes()
        resort = resort or self.rebuilds % self.RESORT_EVERY == 0
        t0 = time.perf_counter()
        res = K.rebuild_lists(self.x, self.p, self.p2, self.v, self.xa, self.cnt, self.pid, self.x2, self.v2, self.xa2,
                              self.cnt2, self.pid2, self.cid, self.perm, self.order, self.act, self.xb,
                              self.nb, self.nnb, self.lam, self.cell_count, self.cell_start, self.cell_cursor,
                              self.gout, self.bsum, self.n, self._list_radius_m, self._sleep_steps(), int(everyone),
                              int(resort), ser, light, par)
        self._count_launch(t0)
        self._rebuilt(int(res[0]), int(res[1]), int(res[2]))

    @property
    def _list_radius_m(self) -> float:
        r = self.material.radius_m
        return 2 * r + self.params.skin_radii * r

    def _sleep_steps(self) -> int:
        return int(self.params.sleep_substeps) if self.params.sleeping else 1 << 30

    def _rebuilt(self, na: int, k: int, finite: int) -> None:
        """Book-keeping after a rebuild (counts, the checks that a rebuild can fail)."""
        self.rebuilds += 1
        self._force_rebuild = False
        if not finite:
            raise SimulationError("non-finite particle positions (the simulation blew up)")
        self.na = na
        self.max_neighbours = k
        if k > K.MAX_NEIGHBOURS:
            raise SimulationError(f"a particle has {k} neighbours within {self._list_radius_m * 1e3:.2f} mm (more than "
                                  f"{K.MAX_NEIGHBOURS}): the packing is crushed (the simulation blew up)")

    #: fewest active particles for which the heavy passes run as parallel loops on a multi-threaded
    #: CPU (a parallel loop costs ~50 us to dispatch on Taichi's CPU backend, even with nothing to do;
    #: on the 2-core machine, all awake: 3000 grains 3.0 ms serial vs 3.8-4.4 ms parallel, 6000 equal,
    #: 10 000 12.8-13.5 vs 12.5 ms). Serial substeps also run many to a launch (:meth:`advance`), and
    #: an episode below the threshold compiles one variant of the big kernel, not two.
    PARALLEL_MIN_ACTIVE = 10000
    #: on the CPU too, every loop parallel and the sort of the GPU path (tests: the same results);
    #: 2: with the cell slots claimed in reverse particle order, as threads on a GPU may claim them
    GPU_LOOPS_ON_CPU = 0
    #: every overlap-bound pass visits every awake grain (tests: the same as visiting only those
    #: next to a grain the previous pass moved, see :func:`kernels._deep_overlap_pass`)
    OVERLAP_PASSES_VISIT_ALL = False

    def _loop_modes(self) -> tuple[bool, bool, int]:
        """``(light, heavy, par)``: whether the light loops (copies, prediction, bounds, counting)
        and the heavy passes (contacts, neighbour search) run serially, and whether the sort and the
        active list use the parallel algorithms of the GPU (prefix sums, atomic slots) instead of
        serial loops. Results are the same in every mode (Jacobi passes, stable sorts)."""
        if current_arch() != "cpu" or self.GPU_LOOPS_ON_CPU:
            return False, False, int(self.GPU_LOOPS_ON_CPU) if current_arch() == "cpu" else 1
        return True, cpu_threads() == 1 or self.na < self.PARALLEL_MIN_ACTIVE, 0

    #: run serial-mode substeps as one launch of :func:`kernels.substeps` (see :meth:`advance`);
    #: ``False``: one launch per substep (tests: the same bits either way)
    MULTI_STEP = True
    #: substeps per launch of :func:`kernels.substeps` at most
    MAX_STEPS_PER_LAUNCH = 4096

    def substep(self) -> dict:
        """Advance one substep; returns ``{'max_speed_mps', 'awake'}`` of this substep.

        One launch of :func:`sandsim.world.sim.kernels.substep` (plus a prediction after the particles
        or their sleep state were changed from outside)."""
        if self.n == 0:
            self.time_s += self.params.dt_s
            return {"max_speed_mps": 0.0, "awake": 0}
        pr = self.params
        dt = pr.dt_s
        sleep_steps = self._sleep_steps()
        r = self.material.radius_m
        light, ser, par = self._loop_modes()
        prm = self._prm  # on the CPU the kernel reads the NumPy array in place (no upload launch)
        res = self._res  # ... and writes its results into one
        if current_arch() != "cpu":
            res = self.res
            prm = self.prm
            if self._prm_dirty:
                self.prm.from_numpy(self._prm)
                self._prm_dirty = False
        self._ensure_predicted()
        # the lists hold every contact while no particle is more than half the skin from where it
        # was at the build (a margin of 0.1 r covers the corrections within the substep); woken
        # particles need lists of their own
        rebuild = bool(self._force_rebuild or self._last_out[4] > 0
                       or self._moved + 0.1 * r > 0.5 * pr.skin_radii * r)
        resort = rebuild and self.rebuilds % self.RESORT_EVERY == 0
        t0 = time.perf_counter()
        K.substep(self.x, self.p, self.p2, self.v, self.xb, self.xa, self.cnt, self.pid, self.x2, self.v2,
                  self.xa2, self.cnt2, self.pid2, self.cid, self.perm, self.order, self.act,
                  self.flag, self.nb, self.nnb, self.wsh, self.lam, self.lams, self.cell_count,
                  self.cell_start, self.cell_cursor, prm, self.out, self.gout, self.bsum, res, self.n, self.na,
                  int(rebuild), int(resort),
                  self._list_radius_m, sleep_steps, int(pr.prestab_iterations),
                  int(pr.iterations), int(pr.overlap_passes), dt, pr.gravity_mps2, pr.speed_cap_mps,
                  math.exp(-pr.damping_per_s * dt),
                  pr.sleep_speed_mps, ser, light, par, bool(self.OVERLAP_PASSES_VISIT_ALL))
        out = res.copy() if res is self._res else res.to_numpy()
        self._count_launch(t0)
        self._last_out = out
        self._moved = float(out[5])
        self.time_s += dt
        self.substeps += 1
        if rebuild:
            self._rebuilt(int(out[6]), int(out[7]), int(out[8]))
        self._check_escaped(out)
        return {"max_speed_mps": float(out[0]), "awake": int(out[3])}

    def _ensure_predicted(self) -> None:
        """The prediction of the next substep, after the particles or their sleep state were
        changed from outside (a substep predicts its successor at its end)."""
        pr = self.params
        key = (pr.dt_s, pr.gravity_mps2, self._sleep_steps())
        if self._predicted != key:
            light = self._loop_modes()[0]
            t0 = time.perf_counter()
            self._moved = K.predict(self.x, self.p, self.v, self.xb, self.cnt, self.act, self.na, pr.dt_s,
                                    pr.gravity_mps2, key[2], light)
            self._count_launch(t0)
        self._predicted = key

    def _count_launch(self, t0: float) -> None:
        self.launches += 1
        self.kernel_s += time.perf_counter() - t0

    def _check_escaped(self, out) -> None:
        if out[2] > 0:
            x0, x1, y0, y1, zmax = self.bounds_m
            raise SimulationError(
                f"{int(out[2])} particle(s) became non-finite or left the domain "
                f"x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}], z in [0, {zmax:g}] m at t = {self.time_s:.3f} s "
                f"(the simulation blew up)")

    def tool_rows(self, poses, half_width_m: float) -> np.ndarray:
        """The spatula's per-substep rows for :meth:`advance`: ``poses`` is ``(S + 1, 4)``
        ``(x, y, z_bottom, yaw_rad)``, the pose at the start and after each of ``S`` substeps.
        Row ``s`` holds exactly what :meth:`set_tool` writes for ``(poses[s + 1], poses[s])``."""
        poses = [tuple(float(c) for c in row) for row in poses]
        rows = np.empty((len(poses) - 1, 11), dtype=np.float32)
        iters = max(1, int(self.params.iterations))
        r02 = 0.2 * self.material.radius_m
        for k in range(1, len(poses)):
            x, y, z, yaw = poses[k]
            px, py, pz, pyaw = poses[k - 1]
            step = math.dist((x, y, z), (px, py, pz)) + abs(yaw - pyaw) * half_width_m
            rows[k - 1] = (x, y, z, math.cos(yaw), math.sin(yaw), px, py, pz, math.cos(pyaw), math.sin(pyaw),
                           (step + r02) / iters)
        return rows

    def advance(self, steps: int, tool: np.ndarray | None = None, rest_every: int = 0,
                rest_speed_mps: float = 0.0) -> dict:
        """Advance up to ``steps`` substeps with as few launches as the loop mode allows.

        Args:
            steps: substeps to run.
            tool: ``None`` (the spatula as set), or the :meth:`tool_rows` of these substeps (the
                spatula must have been placed with :meth:`set_tool` for its size).
            rest_every: with ``c > 0``, stop after every ``c``-th substep at which no grain is
                awake or the fastest moves slower than ``rest_speed_mps`` (the rest test of
                :meth:`sandsim.world.sim.Scene.settle`).

        While every loop runs serially (the CPU with one thread, or fewer awake grains than
        :attr:`PARALLEL_MIN_ACTIVE`), up to :attr:`MAX_STEPS_PER_LAUNCH` substeps are one launch of
        :func:`kernels.substeps`, which takes the host's decisions on the device in the same
        arithmetic; otherwise one launch per substep. Either way the same bits result.

        Returns ``{'substeps', 'max_speed_mps' (over them), 'last_max_speed_mps', 'awake',
        'at_rest'}``."""
        steps = int(steps)
        done, vmax, at_rest = 0, 0.0, False
        last = {"max_speed_mps": 0.0, "awake": self.n}
        while done < steps and not at_rest:
            light, ser, par = self._loop_modes()
            if self.MULTI_STEP and self.n and current_arch() == "cpu" and ser and light and not par:
                k, v, at_rest = self._launch_steps(min(steps - done, self.MAX_STEPS_PER_LAUNCH), tool, done,
                                                   rest_every, rest_speed_mps)
                done += k
                vmax = max(vmax, v)
                last = {"max_speed_mps": float(self._last_out[0]), "awake": int(self._last_out[3])}
                continue
            if tool is not None:
                self._set_tool_row(tool[done])
            last = self.substep()
            done += 1
            vmax = max(vmax, last["max_speed_mps"])
            if rest_every > 0 and done % rest_every == 0:
                at_rest = last["awake"] == 0 or last["max_speed_mps"] < rest_speed_mps
        return {"substeps": done, "max_speed_mps": vmax, "last_max_speed_mps": last["max_speed_mps"],
                "awake": last["awake"], "at_rest": bool(at_rest)}

    def _set_tool_row(self, row) -> None:
        self._S[6:16] = row[0:10]
        self._T[9] = row[10]
        self._prm_dirty = True

    def _launch_steps(self, k: int, tool, offset: int, rest_every: int, rest_speed_mps: float):
        """One launch of :func:`kernels.substeps` for up to ``k`` substeps (rows ``offset:`` of
        ``tool``); the host's book-keeping as after as many :meth:`substep` calls."""
        pr = self.params
        r = self.material.radius_m
        self._ensure_predicted()
        ictl = np.zeros(16, np.int32)
        fctl = np.zeros(8, np.float64)
        ictl[0:8] = (k, int(self._force_rebuild), self.rebuilds, self.RESORT_EVERY, int(tool is not None),
                     int(rest_every), self.PARALLEL_MIN_ACTIVE if cpu_threads() > 1 else 1 << 30,
                     offset % rest_every if rest_every > 0 else 0)
        ictl[9:11] = (self.n, self.na)
        ictl[14:16] = (self.max_neighbours, 1)
        fctl[0:5] = (0.1 * r, 0.5 * pr.skin_radii * r, rest_speed_mps, self._moved, float(self._last_out[4]))
        rows = np.ascontiguousarray(tool[offset:offset + k]) if tool is not None else self._no_tool
        dt = pr.dt_s
        t0 = time.perf_counter()
        K.substeps(self.x, self.p, self.p2, self.v, self.xb, self.xa, self.cnt, self.pid, self.x2, self.v2,
                   self.xa2, self.cnt2, self.pid2, self.cid, self.perm, self.order, self.act,
                   self.flag, self.nb, self.nnb, self.wsh, self.lam, self.lams, self.cell_count,
                   self.cell_start, self.cell_cursor, self._prm, self.out, self.gout, self.bsum, self._res, rows, ictl,
                   fctl, self._list_radius_m, self._sleep_steps(), int(pr.prestab_iterations), int(pr.iterations),
                   int(pr.overlap_passes), dt, pr.gravity_mps2, pr.speed_cap_mps, math.exp(-pr.damping_per_s * dt),
                   pr.sleep_speed_mps, bool(self.OVERLAP_PASSES_VISIT_ALL))
        self._count_launch(t0)
        done, stop, nreb = int(ictl[8]), int(ictl[11]), int(ictl[12])
        out = self._res.copy()
        self._last_out = out
        self._moved = float(out[5])
        for _ in range(done):  # the same float sum as one substep at a time
            self.time_s += dt
        self.substeps += done
        if done:
            self._force_rebuild = False
        if nreb:
            self.rebuilds += nreb - 1
            self._rebuilt(int(ictl[13]), int(ictl[14]), int(ictl[15]))
        self._check_escaped(out)
        return done, float(fctl[5]), stop == 1

    _no_tool = np.zeros((1, 11), np.float32)

    # ------------------------------------------------------------------------------------------
    def max_overlap_m(self) -> tuple[float, float]:
        """Largest particle-particle overlap and table penetration (m), on a fresh neighbour list."""
        if self.n == 0:
            return 0.0, 0.0
        self.rebuild(everyone=True)
        self._force_rebuild = True  # back to lists of the awake particles only
        K.max_overlap(self.x, self.nb, self.nnb, self.n, 2 * self.material.radius_m, self.out)
        o = self.out.to_numpy()
        return float(max(o[0], 0.0)), float(max(o[1], 0.0))

    def surface_heights(self, grid) -> np.ndarray:
        """Per-cell top-surface height (m) of the particles on ``grid`` (a planners Grid)."""
        import taichi as ti

        h = ti.ndarray(ti.f32, grid.shape)
        K.surface_heights(self.x, self.n, self.material.radius_m, h, grid.origin_m[0], grid.origin_m[1],
                          grid.resolution_m)
        return h.to_numpy().astype(float)
