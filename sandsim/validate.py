"""Physical validation of the simulator: ``python -m sandsim.validate [material=sand] [seed=0] [quick=false]``.

Prints a table ``check | measured | reference | pass`` and exits non-zero when a check fails.
The checks (the tests in ``tests/test_sim_physics.py`` call the same functions):

* a lifted-cylinder pile (particles fill a tube on the table, the tube is lifted at 0.1 m/s):
  particle count conserved, no NaN, maximum overlap under 2 % of the diameter, a resting pile's
  maximum speed under 1e-3 m/s and its height map moving under 1 mm over 1 s, and its angle of
  repose (from the 2 cm height map) inside the material's documented range;
* free fall against ``z0 - g t^2 / 2``;
* axisymmetric column collapse over aspect ratios 2-6 (median fit over seeds 0-2): the fitted runout law
  ``(R_inf - R0) / R0 = c a^e`` has ``e = 0.5 +- 0.15`` and ``c`` within 30 % of 1.6 (Lube et al.
  2004, J. Fluid Mech. 508; Lajeunesse et al. 2004, Phys. Fluids 16);
* a sweep through a settled pile moves material along its direction and conserves the sensed
  height-map volume within 15 %;
* the blade at the walls at the default clearances (:func:`wall_checks`): nothing escapes or stays
  squeezed, and a sweep along a wall carries what stood against it;
* (all materials) rounded gravel settles flatter than sharp grit.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from tabletop.heightmap import Grid, Sweep

__all__ = ["Check", "lifted_cylinder_pile", "pile_checks", "free_fall_check", "column_collapse",
           "collapse_checks", "sweep_checks", "wall_checks", "main"]

G = 9.81


@dataclass
class Check:
    """One row of the validation table."""

    name: str
    measured: float
    reference: str
    passed: bool
    detail: dict = field(default_factory=dict)

    def row(self) -> str:
        return f"| {self.name} | {self.measured:.4g} | {self.reference} | {'PASS' if self.passed else 'FAIL'} |"


def _scene(material, **kw):
    from sandsim.world.sim import Scene
    from sandsim.world.sim.runtime import current_arch

    kw.setdefault("arch", current_arch() or "cpu")  # the architecture main() started (arch=...)
    return Scene(material, **kw)


def lifted_cylinder_pile(material="sand", seed: int = 0, n_particles: int = 4000, radius_m: float = 0.04,
                         lift_speed_mps: float = 0.1, centre_m=(0.25, 0.25), max_settle_s: float = 6.0):
    """A pile made by the lifting-cylinder method: ``n_particles`` fill a tube of ``radius_m``
    standing on the table, settle in it for 0.3 s, then the tube rises at ``lift_speed_mps`` and
    the material flows out under its edge into a cone. Returns the settled :class:`Scene`."""
    from sandsim.world.sim.spawn import spawn_cylinder

    scene = _scene(material)
    rng = np.random.default_rng([seed, 11])
    pos = spawn_cylinder(centre_m, radius_m, n_particles, scene.material.radius_m, rng)
    scene.place_particles(pos)
    s = scene.solver
    s.set_cylinder(centre_m, radius_m, 0.0)
    scene.step(0.3)
    top = float(s.positions()[:, 2].max())
    z = 0.0
    while z < top + 0.01:
        z += lift_speed_mps * scene.params.dt_s
        s.set_cylinder(centre_m, radius_m, z)
        s.substep()
    s.set_cylinder(None)
    scene.settle(max_settle_s, speed_mps=0.0)  # until every grain sleeps (or max_settle_s)
    scene.pile_centre_m = centre_m
    scene.spawned = n_particles
    return scene


def pile_checks(scene, rest_s: float = 1.0) -> list[Check]:
    """Invariants and the angle of repose of a settled pile (see the module docstring)."""
    from sandsim.world.sim.analysis import angle_of_repose_deg

    m = scene.material
    x = scene.positions()
    checks = [
        Check("particle count conserved", scene.n, f"= {scene.spawned}", scene.n == scene.spawned),
        Check("non-finite positions", float((~np.isfinite(x)).sum()), "= 0", bool(np.all(np.isfinite(x)))),
    ]
    ov = scene.max_overlap_m() / m.diameter_m
    checks.append(Check("max overlap after settling / d", ov, "< 0.02", ov < 0.02))
    h0 = scene.surface_heights()
    vmax = 0.0
    for _ in range(int(round(rest_s * scene.params.substep_hz))):
        vmax = max(vmax, scene.solver.substep()["max_speed_mps"])
    h1 = scene.surface_heights()
    checks.append(Check("resting pile max speed over 1 s (m/s)", vmax, "< 1e-3", vmax < 1e-3))
    dh = float(np.abs(h1 - h0).max())
    checks.append(Check("resting height map change over 1 s (m)", dh, "< 1e-3", dh < 1e-3))
    angle = angle_of_repose_deg(h1, scene.grid.resolution_m, scene.grid.origin_m)
    lo, hi = m.repose_deg
    checks.append(Check(f"angle of repose, {m.name} (deg)", angle, f"[{lo:g}, {hi:g}] ({m.repose_source.split(':')[0]})",
                        lo <= angle <= hi))
    return checks


def free_fall_check(material="sand", drop_m: float = 0.25) -> Check:
    """A single particle dropped from rest: ``z(t) = z0 - g t^2 / 2`` until it lands. Symplectic
    Euler lags by ``g dt t / 2``; the tolerance is 1 % of the fall height."""
    scene = _scene(material)
    r = scene.material.radius_m
    z0 = drop_m + r
    scene.place_particles(np.array([[0.25, 0.25, z0]]))
    scene.solver.params.sleeping = False
    dt = scene.params.dt_s
    err = 0.0
    t_land = np.sqrt(2 * (drop_m - 0.01) / G)
    for _ in range(int(t_land / dt)):
        scene.solver.substep()
        z = float(scene.solver.positions()[0, 2])
        err = max(err, abs(z - (z0 - 0.5 * G * scene.time_s**2)))
    scene.solver.params.sleeping = True
    tol = 0.01 * drop_m
    return Check("free fall max |z - (z0 - g t^2/2)| (m)", err, f"< {tol:g} (1% of {drop_m} m)", err < tol)


def column_collapse(material="sand", aspect: float = 3.0, radius_m: float = 0.04, seed: int = 0,
                    centre_m=(0.25, 0.25), max_settle_s: float = 3.0) -> dict:
    """Axisymmetric collapse of a column of initial radius ``radius_m`` and aspect ratio
    ``a = H0 / R0``: the column settles in a tube, the tube vanishes, the material spreads.
    Returns ``{'aspect', 'R0', 'H0', 'Rinf', 'runout'}`` with ``runout = (R_inf - R0) / R0``;
    ``H0`` is measured on the settled column and ``R_inf`` is the radius holding 99 % of the
    grains plus one grain radius."""
    from sandsim.world.sim.analysis import runout_radius_m
    from sandsim.world.sim.spawn import spawn_cylinder

    scene = _scene(material, grid=Grid.for_workspace((1.0, 1.0), 0.02), z_max_m=1.0)
    m = scene.material
    n = int(round(m.packing_fraction * np.pi * radius_m**2 * aspect * radius_m / m.particle_volume_m3))
    c = (0.5, 0.5)
    pos = spawn_cylinder(c, radius_m, n, m.radius_m, np.random.default_rng([seed, 13]))
    scene.place_particles(pos)
    s = scene.solver
    s.set_cylinder(c, radius_m, 0.0)
    scene.settle(2.0, speed_mps=5e-3)
    x = scene.positions()
    H0 = float(np.quantile(x[:, 2], 0.99) + m.radius_m)
    s.set_cylinder(None)
    scene.settle(max_settle_s)
    R = runout_radius_m(scene.positions(), c) + m.radius_m
    return {"aspect": H0 / radius_m, "R0": radius_m, "H0": H0, "Rinf": R, "runout": (R - radius_m) / radius_m,
            "n": n}


def collapse_checks(material="sand", aspects=(2.0, 3.0, 4.5, 6.0), radius_m: float = 0.04,
                    seeds=(0, 1, 2)) -> list[Check]:
    """The runout law fitted per seed (``len(aspects)`` columns each, packed from the seed's
    random jitter); the checks take the median exponent and prefactor over the seeds (a single
    seed's fit moved by 0.16 in the prefactor from seed to seed)."""
    from sandsim.world.sim.analysis import fit_power_law

    fits, detail = [], {}
    for seed in seeds:
        runs = [column_collapse(material, a, radius_m, seed=seed) for a in aspects]
        a = np.array([r["aspect"] for r in runs])
        y = np.array([r["runout"] for r in runs])
        c, e = fit_power_law(a, y)
        fits.append((c, e))
        detail[f"seed {seed}"] = {"aspects": a.round(2).tolist(), "runouts": y.round(3).tolist(),
                                  "prefactor": round(c, 3), "exponent": round(e, 3)}
    c = float(np.median([f[0] for f in fits]))
    e = float(np.median([f[1] for f in fits]))
    n = f"median of {len(fits)} seeds"
    return [Check(f"column collapse runout exponent ({n})", e, "0.5 +- 0.15 (Lube 2004; Lajeunesse 2004)",
                  abs(e - 0.5) <= 0.15, detail),
            Check(f"column collapse runout prefactor ({n})", c, "1.6 +- 30%", abs(c - 1.6) <= 0.3 * 1.6, detail)]


def sweep_checks(material="sand", seed: int = 0) -> list[Check]:
    """A 7 cm spatula swept 0.15 m through a settled blob: the sensed height-map centroid moves
    along the sweep direction, and the sensed volume stays within 15 %."""
    from sandsim.tasks.inits import InitialDistribution

    scene = _scene(material)
    init = InitialDistribution("blob1", seed=seed, pile_radius_m=0.08, jitter_m=0.0)
    scene.spawn(init, 4e-4, np.random.default_rng([seed, 17]))
    h0 = scene.heightmap()
    sweep = Sweep(np.array([0.17, 0.25]), np.array([0.37, 0.25]))
    info = scene.execute_sweep(sweep)
    h1 = scene.heightmap()
    c = h0.centres_m()

    def centroid(hm):
        w = hm.heights_m.ravel()
        return (c * w[:, None]).sum(0) / w.sum()

    shift = centroid(h1) - centroid(h0)
    along = float(shift @ sweep.direction)
    across = float(abs(shift @ sweep.normal))
    ratio = h1.volume_m3 / h0.volume_m3
    return [Check("sweep: centroid shift along the sweep (m)", along, "> 0.01", along > 0.01, info),
            Check("sweep: |centroid shift across the sweep| (m)", across, f"< along / 3 = {along / 3:.4f}",
                  across < along / 3),
            Check("sweep: height-map volume after / before", ratio, "1 +- 0.15", abs(ratio - 1) <= 0.15)]


def wall_checks(material="sand", seed: int = 0, clearance_m: float = 0.002,
                face_clearance_m: float | None = None, volume_m3: float = 5e-4) -> list[Check]:
    """The blade at the walls (issue 25), kept ``clearance_m`` off them (``face_clearance_m`` toward a
    wall its face drives at; :func:`~planners.heightmap.keep_blade_inside`). A uniform layer of
    ``volume_m3``; a sweep pushes a heap into the ``y = 0`` wall, one runs along that wall, one out of
    the ``(0, 0)`` corner and one into the ``x = 0.5`` wall. Checks: the particle count is kept, nothing
    is NaN or leaves the box (the solver stops a run where a grain does), the overlap after settling
    stays under 5 % of ``d`` (no grain is left squeezed between blade and wall; the same four sweeps
    with the blade two diameters off every wall leave 2.2 %, a face clearance of 2 mm flings grains
    out of the box), the sensed volume within
    15 %, and the along-wall sweep takes at least half of the grains whose centres lie within 12 mm of
    that wall along the middle of its path (what the heap left against the wall)."""
    from sandsim.tasks.inits import InitialDistribution
    from sandsim.world.sim.scene import SpatulaParams

    spatula = SpatulaParams(wall_clearance_m=clearance_m, wall_face_clearance_m=face_clearance_m)
    scene = _scene(material, spatula=spatula)
    spawned = scene.spawn(InitialDistribution("uniform", seed=seed), volume_m3, np.random.default_rng([seed, 25]))
    d = scene.material.diameter_m
    v0 = scene.heightmap().volume_m3
    x0, x1, y0, y1 = scene.grid.extent_m

    def in_strip(x):
        return int(np.sum((x[:, 1] < y0 + 0.012) & (x[:, 0] > x0 + 0.15) & (x[:, 0] < x0 + 0.35)))

    sweeps = [Sweep(np.array([x0 + 0.25, y0 + 0.25]), np.array([x0 + 0.25, y0])),   # a heap into a wall
              Sweep(np.array([x0 + 0.05, y0]), np.array([x0 + 0.45, y0])),          # along that wall
              Sweep(np.array([x0, y0]), np.array([x0 + 0.2, y0 + 0.2])),            # out of a corner
              Sweep(np.array([x0 + 0.25, y0 + 0.25]), np.array([x1, y0 + 0.25]))]   # into a wall
    lost, counts = 0.0, []
    for sw in sweeps:
        counts.append(in_strip(scene.positions()))
        lost = max(lost, scene.execute_sweep(sw)["lost_volume_m3"])
    scene.settle(1.0)
    x = scene.positions()
    ov = scene.max_overlap_m() / d
    ratio = scene.heightmap().volume_m3 / v0
    before, after = counts[1], counts[2]
    taken = 1.0 - after / before if before else float("nan")
    tag = f"walls at {1000 * clearance_m:g} mm"
    return [Check(f"{tag}: particle count conserved", scene.n, f"= {spawned}", scene.n == spawned),
            Check(f"{tag}: non-finite positions", float((~np.isfinite(x)).sum()), "= 0", bool(np.all(np.isfinite(x)))),
            Check(f"{tag}: volume outside the box (m^3)", lost, "= 0", lost == 0.0),
            Check(f"{tag}: max overlap after settling / d", ov, "< 0.05", ov < 0.05),
            Check(f"{tag}: height-map volume after / before", ratio, "1 +- 0.15", abs(ratio - 1) <= 0.15),
            Check(f"{tag}: share of the wall strip's grains the along-wall sweep takes", taken, ">= 0.5",
                  bool(taken >= 0.5), {"before": before, "after": after})]


def main(argv=None) -> int:
    args = dict(a.split("=", 1) for a in (argv if argv is not None else sys.argv[1:]) if "=" in a)
    unknown = sorted(set(args) - {"material", "seed", "quick", "arch"})
    if unknown:
        print(f"sandsim.validate: unknown option(s) {unknown}; usage: python -m sandsim.validate "
              f"[material=<name>|all] [seed=0] [quick=false] [arch=cpu]", file=sys.stderr)
        return 2
    from sandsim.world.sim import ensure_taichi, material_names

    names = material_names()
    material = args.get("material", "sand")
    if material != "all" and material not in names:
        print(f"sandsim.validate: material={material!r} is not a material; valid: {', '.join(names)}, all",
              file=sys.stderr)
        return 2
    ensure_taichi(args.get("arch", "cpu"))
    seed = int(args.get("seed", 0))
    quick = args.get("quick", "false").lower() in ("1", "true", "yes")
    materials = names if material == "all" else [material]
    checks: list[Check] = [free_fall_check(materials[0])]
    angles = {}
    for name in materials:
        pile = lifted_cylinder_pile(name, seed)
        rows = pile_checks(pile)
        angles[name] = rows[-1].measured
        checks += rows
    if "gravel" in angles and "grit" in angles:
        checks.append(Check("gravel (rounded) flatter than grit (sharp): difference (deg)",
                            angles["grit"] - angles["gravel"], "> 0", angles["grit"] > angles["gravel"]))
    checks += sweep_checks(materials[0], seed)
    checks += wall_checks(materials[0], seed)
    if not quick:
        checks += collapse_checks(materials[0])
    print("| check | measured | reference | pass |")
    print("|---|---|---|---|")
    for c in checks:
        print(c.row())
    for c in checks:  # the per-seed column-collapse fits behind the medians
        if c.name.startswith("column collapse runout exponent"):
            print()
            for key, fit in c.detail.items():
                print(f"column collapse, {key}: prefactor {fit['prefactor']}, exponent {fit['exponent']} "
                      f"(aspect ratios {fit['aspects']}, runouts {fit['runouts']})")
    failed = [c.name for c in checks if not c.passed]
    print(f"\n{len(checks) - len(failed)}/{len(checks)} checks passed" + (f"; FAILED: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
