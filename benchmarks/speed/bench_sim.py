"""Simulator speed: particle-iterations per second and real-time factor on a settled 10k-particle
pile, a per-stage breakdown, and (with ``--episode``) the wall time of the default 50-sweep letter
episode as a first run (empty Taichi offline cache and pile cache) and warm, each with its breakdown
(start-up, reset, planning, execution, sensing, metrics, logging; solver launches and kernel time). Prints a Markdown block for benchmarks/RESULTS.md ("Simulator" section).

    .venv/bin/python benchmarks/speed/bench_sim.py [--particles 10000] [--seconds 0.5] [--episode] [--profile]
                                                   [--floor] [--arch cpu|cuda|vulkan]

``--profile`` runs Taichi's kernel profiler over the all-awake run and prints the parallel loops
that take the most time (``substep_..._kernel_N``: the N-th loop of the fused substep; with serial
loops consecutive loops merge into one ``..._serial`` task).

Particle-iterations = particles x contact iterations x substeps (the main solve; the
pre-stabilisation and friction passes come on top and are included in the wall time).

``--floor`` times what no solver of this design can go below on this machine: only the 4 contact
iterations of a substep, as bare particle-particle passes (snapshot copy, then every particle
applies its contacts one after the other; no shapes, friction, rebuild or update) on the pile's
own neighbour lists, in Taichi (serial and parallel loops) and, where a C compiler is found, in
plain C with OpenMP (``benchmarks/speed/floor_pass.c``, ``-O3 -march=native``) on 1 and 2 threads.

``--arch cuda`` (or ``vulkan``) runs the same benchmark on a GPU, where the goal of 20 M
particle-iterations/s is meant to be checked (the serial-loop row is then left out).
"""

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def settled_scene(n_particles: int, seed: int = 0):
    from sandsim.tasks.inits import InitialDistribution
    from sandsim.world.sim import Scene
    from sandsim.world.sim.runtime import current_arch

    scene = Scene("sand", arch=current_arch() or "cpu")
    volume = n_particles * scene.material.particle_volume_m3 / scene.material.packing_fraction
    init = InitialDistribution("blob1", seed=seed)
    scene.spawn(init, volume, np.random.default_rng(seed), settle=True, max_settle_s=4.0)
    return scene


def timed_run(scene, seconds: float, sleeping: bool, serial: bool = False) -> dict:
    """Substeps for ``seconds`` of simulated time after waking every grain; ``serial``: every loop
    serial (as on one thread), else the heavy passes run parallel above the solver's threshold."""
    import taichi as ti

    solver = scene.solver
    solver.PARALLEL_MIN_ACTIVE = 1 << 30 if serial else type(solver).PARALLEL_MIN_ACTIVE
    solver.params.sleeping = sleeping
    solver.wake_all()
    steps = int(round(seconds * solver.params.substep_hz))
    for _ in range(40):  # warm-up (compilation of every kernel variant, caches)
        solver.substep()
    ti.sync()
    r0 = solver.rebuilds
    t0 = time.perf_counter()
    c0 = os.times()
    awake = 0
    for _ in range(steps):
        awake += solver.substep()["awake"]
    ti.sync()
    wall = time.perf_counter() - t0
    c1 = os.times()
    del solver.PARALLEL_MIN_ACTIVE
    it = solver.params.iterations
    return {"wall_s": wall, "sim_s": steps * solver.params.dt_s, "substeps": steps,
            "pit_per_s": solver.n * it * steps / wall, "awake_pit_per_s": awake * it / wall,
            "rtf": steps * solver.params.dt_s / wall, "ms_per_substep": 1e3 * wall / steps,
            "rebuilds_per_substep": (solver.rebuilds - r0) / steps, "awake_mean": awake / steps,
            "cores_used": (c1.user - c0.user + c1.system - c0.system) / wall}


def stage_breakdown(scene, steps: int = 100) -> dict:
    """Milliseconds per substep of each stage (synchronised around each launch)."""
    import taichi as ti

    from sandsim.world.sim import kernels as K

    s = scene.solver
    pr = s.params
    pr.sleeping = False
    s.wake_all()
    P = s._prm  # read in place on the CPU
    dt = pr.dt_s
    big = 1 << 30
    acc = {"predict": 0.0, "rebuild": 0.0, "shares": 0.0, "prestabilise": 0.0, "solve": 0.0, "friction": 0.0, "update": 0.0}

    def t(name, fn):
        ti.sync()
        a = time.perf_counter()
        res = fn()
        ti.sync()
        acc[name] += time.perf_counter() - a
        return res

    light = s._loop_modes()[0]  # serial on the CPU, parallel on a GPU
    for _ in range(steps):
        t("predict", lambda: K.predict(s.x, s.p, s.v, s.xb, s.cnt, s.act, s.na, dt, pr.gravity_mps2, big,
                                       light))
        t("rebuild", s.rebuild)
        a = (s.act, s.na)
        t("shares", lambda: K.contact_shares(s.x, s.cnt, s.nb, s.nnb, s.wsh, *a, P, big))
        t("prestabilise", lambda: K.prestabilise(s.x, s.p, s.p2, s.cnt, s.nb, s.nnb, s.wsh, s.lams, *a, P, big))
        for _ in range(pr.iterations):
            t("solve", lambda: K.solve_contacts(s.x, s.p, s.p2, s.cnt, s.nb, s.nnb, s.wsh, s.lam, s.lams, *a, P, big))
        t("friction", lambda: K.friction(s.x, s.p, s.p2, s.cnt, s.nb, s.nnb, s.wsh, s.lam, s.lams, s.flag, *a, P, big))
        t("update", lambda: K.update(s.x, s.p, s.v, s.xb, s.xa, s.cnt, s.flag, s.nb, s.nnb, *a, s.n, dt, pr.speed_cap_mps,
                                     1.0, pr.sleep_speed_mps, big, P, s.out))
    return {k: 1e3 * v / steps for k, v in acc.items()}


def _bare_kernel():
    import taichi as ti

    V3A = ti.types.ndarray(dtype=ti.math.vec3, ndim=1)
    IA = ti.types.ndarray(dtype=ti.i32, ndim=1)
    IA2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
    FA2 = ti.types.ndarray(dtype=ti.f32, ndim=2)

    @ti.kernel
    def bare_contacts(p: V3A, q: V3A, nb: IA2, nnb: IA, wsh: FA2, lam: FA2, n: ti.i32, d: ti.f32,
                      ser: ti.template()):
        """4 bare Jacobi contact passes: the particle-particle part of ``kernels._solve_contacts``."""
        for _ in ti.static(range(4)):
            ti.loop_config(serialize=ser)
            for i in range(n):
                q[i] = p[i]
            ti.loop_config(serialize=ser)
            for i in range(n):
                pi = p[i]
                for s in range(nnb[i]):
                    j = nb[i, s]
                    dv = pi - q[j]
                    d2 = dv.dot(dv)
                    if d2 < d * d:
                        dist = ti.sqrt(d2)
                        nrm = ti.math.vec3(0.0, 0.0, 1.0)
                        if dist > 1e-9:
                            nrm = dv / dist
                        c = d - dist
                        pi += wsh[i, s] * c * nrm
                        lam[i, s] = lam[i, s] + c
                p[i] = pi

    return bare_contacts


def floor_ms(scene, reps: int = 60) -> dict:
    """Median milliseconds of 4 bare contact passes over all particles of ``scene`` (its lists
    rebuilt for every grain, its shares from the heights): Taichi serial / parallel loops, C on 1
    and 2 threads (``None`` without a C compiler)."""
    import shutil
    import tempfile

    import taichi as ti

    from sandsim.world.sim import kernels as K

    s = scene.solver
    s.rebuild(everyone=True)
    K.contact_shares(s.x, s.cnt, s.nb, s.nnb, s.wsh, s.act, s.na, s._prm, 1 << 30)
    n, d = s.n, 2 * s.material.radius_m
    p0 = s.p.to_numpy()
    p, q = ti.ndarray(ti.math.vec3, s.capacity), ti.ndarray(ti.math.vec3, s.capacity)
    lam = ti.ndarray(ti.f32, (s.capacity, K.MAX_NEIGHBOURS))
    bare = _bare_kernel()
    out = {"mean_list": float(s.nnb.to_numpy()[:n].mean())}
    for name, ser in (("taichi_serial", True), ("taichi_parallel", False)):
        ts = []
        for _ in range(reps):
            p.from_numpy(p0)
            ti.sync()
            a = time.perf_counter()
            bare(p, q, s.nb, s.nnb, s.wsh, lam, n, d, ser)
            ti.sync()
            ts.append(time.perf_counter() - a)
        out[name] = 1e3 * float(np.median(ts))
    cc = shutil.which("cc") or shutil.which("gcc")
    out["c_1"] = out["c_2"] = None
    if cc:
        with tempfile.TemporaryDirectory() as tmp:
            exe = Path(tmp) / "floor_pass"
            r = subprocess.run([cc, "-O3", "-march=native", "-fopenmp", str(ROOT / "benchmarks" / "speed" / "floor_pass.c"),
                                "-o", str(exe), "-lm"], capture_output=True, text=True)
            if r.returncode == 0:
                p0[:n].astype(np.float32).tofile(Path(tmp) / "p.bin")
                s.nb.to_numpy()[:n].astype(np.int32).tofile(Path(tmp) / "nb.bin")
                s.nnb.to_numpy()[:n].astype(np.int32).tofile(Path(tmp) / "nnb.bin")
                s.wsh.to_numpy()[:n].astype(np.float32).tofile(Path(tmp) / "w.bin")
                for threads in (1, 2):
                    r = subprocess.run([str(exe), tmp, str(n), str(K.MAX_NEIGHBOURS)], capture_output=True, text=True,
                                       env={**os.environ, "OMP_NUM_THREADS": str(threads)})
                    out[f"c_{threads}"] = float(r.stdout.strip()) if r.returncode == 0 else None
            else:
                print("floor: C build failed:", r.stderr[-500:], file=sys.stderr)
    s._force_rebuild = True
    return out


def episode_wall_s(arch: str = "cpu", fresh: bool = False) -> tuple[float, str, dict]:
    """Wall time of the default letter episode as a whole process, its one-line summary and its
    ``timing_s`` breakdown. ``fresh``: with empty Taichi offline and pile caches, as a first run
    after a fresh install (each in a temporary folder: the user's caches are left alone)."""
    import json
    import tempfile

    out = Path(tempfile.mkdtemp(prefix="bench_sim_episode_"))
    cmd = [sys.executable, "-m", "sandsim", "+task=letter", "planner=ours", "backend=sim", f"backend.arch={arch}",
           "progress=false",
           f"hydra.run.dir={out}"]
    env = dict(os.environ)
    if fresh:
        env["TI_OFFLINE_CACHE_FILE_PATH"] = tempfile.mkdtemp(prefix="bench_ticache_")
        env["SANDSIM_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench_sandsim_cache_")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    line = (res.stdout.strip().splitlines() or [res.stderr.strip()[-300:]])[-1]
    try:
        timing = json.loads((out / "summary.json").read_text()).get("timing_s", {})
    except (OSError, ValueError):
        timing = {}
    return wall, line, timing


def breakdown(wall: float, timing: dict) -> str:
    """One line: where the episode's wall time went (``summary.json``'s ``timing_s``)."""
    if not timing:
        return "(no timing_s in summary.json)"
    parts = ["reset", "plan", "execute", "observe", "metrics", "logging"]
    inside = timing.get("total", 0.0)
    txt = ", ".join(f"{k} {timing[k]:.1f}" for k in parts if k in timing)
    return (f"{wall:.1f} s process = {wall - inside:.1f} start-up (imports, Hydra, compiling) + {inside:.1f} episode "
            f"({txt}); simulator {timing.get('sim_launches', 0)} launches, {timing.get('sim_kernel_s', 0.0):.1f} s in "
            f"kernels (reset + execute + the camera's render excluded), pile cache {timing.get('pile_cache', '?')}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--episode", action="store_true", help="also time the default 50-sweep letter episode")
    ap.add_argument("--profile", action="store_true", help="Taichi kernel profiler over the all-awake run")
    ap.add_argument("--floor", action="store_true", help="also time 4 bare contact passes (Taichi and C): the floor")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "cuda", "vulkan"],
                    help="Taichi architecture (the serial-loop row is CPU only)")
    args = ap.parse_args()
    from sandsim.world.sim import ensure_taichi

    arch = ensure_taichi(args.arch, kernel_profiler=args.profile)
    load0 = os.getloadavg()
    scene = settled_scene(args.particles)
    print(f"settled {scene.n} particles, {scene.solver.max_neighbours} max neighbours", flush=True)
    if args.profile:
        import taichi as ti

        ti.profiler.clear_kernel_profiler_info()
    awake = timed_run(scene, args.seconds, sleeping=False)
    awake_serial = timed_run(scene, args.seconds, sleeping=False, serial=True) if arch == "cpu" else None
    if args.profile:
        import taichi as ti

        print("Kernel profiler, all-awake run:", flush=True)
        ti.profiler.print_kernel_profiler_info("count")
    stages = stage_breakdown(scene)
    floor = floor_ms(scene) if args.floor else None
    scene = settled_scene(args.particles)
    asleep = timed_run(scene, args.seconds, sleeping=True)
    p = scene.params
    from sandsim.world.sim.runtime import cpu_threads

    threads = cpu_threads()
    lines = [
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Taichi {arch} backend; "
        f"load average before {load0[0]:.2f} (machine shared with other engineers).",
        f"Scene: settled blob1 pile of {scene.n} sand particles (r = {scene.material.radius_m * 1e3:.1f} mm), "
        f"{p.substep_hz:g} Hz substeps x {p.iterations} iterations (+{p.prestab_iterations} pre-stabilisation, 1 friction pass).",
        "",
        "| mode | ms / substep | particle-iterations / s | real-time factor | rebuilds / substep | cores used |",
        "|---|---|---|---|---|---|",
        f"| all awake (sleeping off), {f'{threads} threads' if arch == 'cpu' else arch} | {awake['ms_per_substep']:.2f} | {awake['pit_per_s'] / 1e6:.1f} M | "
        f"{awake['rtf']:.2f} | {awake['rebuilds_per_substep']:.2f} | {awake['cores_used']:.2f} |",
        f"| all awake (sleeping off), serial loops | {awake_serial['ms_per_substep']:.2f} | "
        f"{awake_serial['pit_per_s'] / 1e6:.1f} M | {awake_serial['rtf']:.2f} | "
        f"{awake_serial['rebuilds_per_substep']:.2f} | {awake_serial['cores_used']:.2f} |" if awake_serial else
        "| all awake (sleeping off), serial loops | - | - | - | - | - |",
        f"| resting pile, sleeping on | {asleep['ms_per_substep']:.2f} | {asleep['pit_per_s'] / 1e6:.1f} M (nominal) | "
        f"{asleep['rtf']:.2f} | {asleep['rebuilds_per_substep']:.2f} | {asleep['cores_used']:.2f} |",
        "",
        "Stages, all awake, ms per substep: " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items())
        + " (each stage its own launch, synchronised, so launch costs are included; rebuild forced every"
          " substep here).",
    ]
    if floor is not None:
        n_it = scene.n * p.iterations

        def fmt(ms):
            return "-" if ms is None else f"{ms:.2f} ms ({n_it / (ms * 1e-3) / 1e6:.0f} M)"

        lines += ["", f"Floor (`--floor`): the {p.iterations} contact iterations of one substep alone, as bare "
                      f"particle-particle passes on this pile's lists (mean {floor['mean_list']:.1f} entries), "
                      "ms per substep (the particle-iterations/s they would allow):",
                  "", "| Taichi, serial | Taichi, parallel loops | C -O3, 1 thread | C -O3 + OpenMP, 2 threads |",
                  "|---|---|---|---|",
                  f"| {fmt(floor['taichi_serial'])} | {fmt(floor['taichi_parallel'])} | {fmt(floor['c_1'])} | "
                  f"{fmt(floor['c_2'])} |"]
    if args.episode:
        first = episode_wall_s(arch, fresh=True)
        warm = episode_wall_s(arch)
        lines += ["", "Default letter episode (`python -m sandsim +task=letter planner=ours backend=sim`), whole process:",
                  f"- first run (empty Taichi and pile caches): {breakdown(first[0], first[2])}",
                  f"- warm: {breakdown(warm[0], warm[2])}", f"- `{warm[1]}`"]
    lines.append(f"Load average after: {os.getloadavg()[0]:.2f}.")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
