"""How much of a sweep's simulated outcome no forward model can predict: the same sweep moved by a
fraction of a millimetre.

    python benchmarks/headroom/jitter.py OUT.jsonl --seeds 10 11 --at 0 5 10 20 29 [--n 6] [--jitter-mm 0.5]
        -- <episode overrides>

Along the shipped planner's own episode (each sweep its own choice), at each step in ``--at`` the
planner's sweep is executed again from the same particle state ``--n`` times with its start and end
moved by independent offsets uniform in ``+-jitter_mm`` (per axis), and the planner's ``k = 10`` best
distinct-start candidates once each (as ``bench_oracle.py`` executes them). One JSON line per step: the
EMD after the unmoved sweep, after its jittered copies, and after the candidates (mm). The spread of
the jittered copies is outcome variation that a model of the map and the sweep cannot see (the
grains' arrangement decides it); the candidates' spread is what an oracle chooses from.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import Sweep, emd_mm  # noqa: E402
from planners.ours import distinct_starts  # noqa: E402


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cut = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--seeds", nargs="+", type=int, required=True)
    ap.add_argument("--at", nargs="+", type=int, required=True)
    ap.add_argument("--n", type=int, default=6)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--jitter-mm", type=float, default=0.5)
    args = ap.parse_args(argv[:cut])
    overrides = argv[cut + 1:]
    from sandsim.envs import compose_config
    from sandsim.experiment.episode import build, episode_rngs, start_episode

    with open(args.out, "a") as log:
        for seed in args.seeds:
            ep = build(compose_config([*overrides, f"seed={seed}", "backend=sim", "progress=false",
                                       "rerun.enabled=false"]))
            planner, world = ep.planner, ep.world
            rng_target, rng_plan = episode_rngs(ep.seed)
            _, target = start_episode(ep, rng_target)
            planner.reset()
            current = world.observe()
            jit = np.random.default_rng([seed, 7])
            for step in range(max(args.at) + 1):
                own = planner(current, target, rng_plan)
                if step in args.at:
                    scene = world.scene
                    pos, vel = scene.solver.positions(), scene.solver.velocities()
                    info = planner.last_info
                    order = np.argsort(-np.asarray(info["scores"]), kind="stable")
                    picks = distinct_starts(order, np.asarray(info["candidate_starts_m"]), args.k)
                    cands = [planner.carried(Sweep(info["candidate_starts_m"][c], info["candidate_ends_m"][c],
                                                   planner.width_m), current, target) for c in picks]
                    d = args.jitter_mm * 1e-3
                    moved = [Sweep(own.start_m + jit.uniform(-d, d, 2), own.end_m + jit.uniform(-d, d, 2), own.width_m)
                             for _ in range(args.n)]
                    out = {}
                    for name, sweeps in (("own", [own, own]), ("jittered", moved), ("candidates", cands)):
                        out[name] = []
                        for s in sweeps:
                            scene.place_particles(pos, vel)
                            world.execute(s)
                            out[name].append(emd_mm(world.observe(), target))
                    scene.place_particles(pos, vel)
                    log.write(json.dumps({"seed": seed, "step": step, "emd_now_mm": emd_mm(current, target),
                                          **{f"{k}_emd_mm": v for k, v in out.items()}}) + "\n")
                    log.flush()
                    j, c = np.array(out["jittered"]), np.array(out["candidates"])
                    print(f"seed {seed} step {step}: own {out['own'][0]:.3f}/{out['own'][1]:.3f}, jittered sd "
                          f"{j.std(ddof=1):.3f} range {np.ptp(j):.3f}, candidates sd {c.std(ddof=1):.3f} "
                          f"range {np.ptp(c):.3f} mm", flush=True)
                world.execute(own)
                before, current = current, world.observe()
                planner.observe(before, own, current)
            world.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
