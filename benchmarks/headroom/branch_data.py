"""Branching transitions: from each state an episode visits, every one of OURS's ``k`` best candidates.

    python benchmarks/headroom/branch_data.py OUT.npz --seeds 100 101 --steps 6 --k 10
        [--follow best|ours] -- <episode overrides, e.g. +experiment=table2 task=sep2 init=blob1>

The data a forward model needs to *rank* sweeps (issue 25): for one state, the outcomes of several
candidate sweeps, not only of the one a planner chose (what ``python -m sandsim.dataset`` records).
For each seed the episode is laid out as ``python -m sandsim`` would (same target, same planner
generator); before each of the first ``--steps`` sweeps the shipped planner plans, and the best-scoring
length of each of its ``k`` best (edge, back-off) pairs (:func:`planners.ours.distinct_starts`) is executed
in the simulator from the same particle state, carried through as the planner runs it. Before step ``--branch-from`` and
between every ``--every``-th step after it the planner's own sweep runs unbranched. ``--variant`` plans with a
``benchmarks/headroom/variants.py`` variant in place of the configured planner. ``--follow
best`` then continues from the candidate with the lowest simulated EMD (the oracle's path),
``--follow ours`` from the planner's own choice.

``OUT.npz`` (written atomically at the end of every seed, so a re-run resumes after the last finished
seed) holds per state ``i``: ``before`` ``(n, nx, ny)``, ``target`` ``(n, nx, ny)`` (float32 m), ``seed``,
``step`` ``(n,)``; per executed candidate ``j``: ``state`` ``(m,)`` (its state's row), ``sweep_m`` ``(m, 4)``
(``x0, y0, x1, y1``), ``after`` ``(m, nx, ny)``, ``emd_after_mm`` ``(m,)``, ``is_ours`` ``(m,)``; and
``width_m``, ``resolution_m``, ``origin_m``, ``overrides``. It reads the simulator, so it is training
data, never part of a planner.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import Sweep, emd_mm  # noqa: E402
from planners.ours import distinct_starts  # noqa: E402
from planners.base import PlannerError, TargetReached  # noqa: E402
from tabletop.io import atomic_save_npz  # noqa: E402

PER_STATE = ("before", "target", "seed", "step")
PER_CAND = ("state", "sweep_m", "after", "emd_after_mm", "is_ours")


def branch_episode(overrides: list[str], seed: int, steps: int, k: int, follow: str, branch_from: int = 0,
                   every: int = 1, variant: str | None = None) -> tuple[dict, dict]:
    """One seed's states and branched candidates (lists per key)."""
    from sandsim.envs import compose_config
    from sandsim.experiment.episode import build, episode_rngs, start_episode

    cfg = compose_config([*overrides, f"seed={seed}", "backend=sim", "progress=false", "rerun.enabled=false"])
    ep = build(cfg)
    if variant:                     # a headroom variant's choices (benchmarks/headroom/variants.py)
        from benchmarks.headroom.variants import make
        ep.planner = make(variant, ep.planner)
    planner, world = ep.planner, ep.world
    rng_target, rng_plan = episode_rngs(ep.seed)
    _, target = start_episode(ep, rng_target)
    planner.reset()
    current = world.observe()
    st = {key: [] for key in PER_STATE}
    cd = {key: [] for key in PER_CAND}
    try:
        for step in range(steps):
            try:
                own = planner(current, target, rng_plan)
            except (PlannerError, TargetReached):
                break
            if step < branch_from or (step - branch_from) % every:
                world.execute(own)
                before, current = current, world.observe()
                planner.observe(before, own, current)
                continue
            info = planner.last_info
            order = np.argsort(-np.asarray(info["scores"]), kind="stable")
            picks = distinct_starts(order, np.asarray(info["candidate_starts_m"]), k)
            sweeps = [planner.carried(Sweep(info["candidate_starts_m"][c], info["candidate_ends_m"][c],
                                            planner.width_m), current, target) for c in picks]
            own_key = np.round(np.r_[own.start_m, own.end_m] * 1e5)
            if not any(np.array_equal(np.round(np.r_[s.start_m, s.end_m] * 1e5), own_key) for s in sweeps):
                sweeps.insert(0, own)          # the planner's choice is always among them
            scene = world.scene
            pos, vel = scene.solver.positions(), scene.solver.velocities()
            row = len(st["seed"])
            st["before"].append(current.heights_m.astype(np.float32))
            st["target"].append(target.heights_m.astype(np.float32))
            st["seed"].append(seed)
            st["step"].append(step)
            outcomes = []
            for s in sweeps:
                scene.place_particles(pos, vel)
                world.execute(s)
                after = world.observe()
                outcomes.append(after)
                cd["state"].append(row)
                cd["sweep_m"].append(np.r_[s.start_m, s.end_m])
                cd["after"].append(after.heights_m.astype(np.float32))
                cd["emd_after_mm"].append(emd_mm(after, target))
                cd["is_ours"].append(bool(np.allclose(np.r_[s.start_m, s.end_m], np.r_[own.start_m, own.end_m])))
            emds = cd["emd_after_mm"][-len(sweeps):]
            j = int(np.argmin(emds)) if follow == "best" else int(np.flatnonzero(cd["is_ours"][-len(sweeps):])[0])
            scene.place_particles(pos, vel)
            world.execute(sweeps[j])
            before, current = current, world.observe()
            planner.observe(before, sweeps[j], current)
            print(f"seed {seed} step {step}: {len(sweeps)} candidates, EMD {min(emds):.2f}-{max(emds):.2f} mm, "
                  f"ours {emds[int(np.flatnonzero(cd['is_ours'][-len(sweeps):])[0])]:.2f}", flush=True)
    finally:
        world.close()
    grid = {"width_m": planner.width_m, "resolution_m": current.resolution_m, "origin_m": np.asarray(current.origin_m)}
    return {**st, **cd}, grid


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--seeds", nargs="+", type=int, required=True)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--follow", choices=("best", "ours"), default="best")
    ap.add_argument("--branch-from", type=int, default=0, help="the planner's own sweeps before this step")
    ap.add_argument("--variant", default=None, help="plan with this variants.py variant (NAME:k=v,...)")
    ap.add_argument("--every", type=int, default=1, help="branch every this many steps from --branch-from")
    argv = list(sys.argv[1:] if argv is None else argv)
    cut = argv.index("--") if "--" in argv else len(argv)
    args = ap.parse_args(argv[:cut])
    args.overrides = argv[cut + 1:]
    out = Path(args.out)
    data = {key: [] for key in PER_STATE + PER_CAND}
    done: set[int] = set()
    if out.exists():
        with np.load(out) as z:
            if list(z["overrides"]) != args.overrides:
                print(f"{out} holds other overrides: {list(z['overrides'])}", file=sys.stderr)
                return 2
            for key in data:
                data[key] = list(z[key])
            done = set(int(s) for s in z["seed"])
    for seed in args.seeds:
        if seed in done:
            continue
        part, grid = branch_episode(args.overrides, seed, args.steps, args.k, args.follow, args.branch_from,
                                    args.every, args.variant)
        offset = len(data["seed"])
        part["state"] = [r + offset for r in part["state"]]
        for key in data:
            data[key].extend(part[key])
        atomic_save_npz(out, **{key: np.asarray(v) for key, v in data.items()}, **grid,
                        overrides=np.asarray(args.overrides))
    return 0


if __name__ == "__main__":
    sys.exit(main())
