"""Model gap: how well the paper's push model and the adaptive sweep model predict real sweeps.

    python benchmarks/lookahead/bench_sweep_model.py [--materials sand gravel grit wood_chips] [--seeds 0 1]
        [--sweeps 30] [--backend sim] [--save transitions.npz] [--load transitions.npz]

Runs simulator episodes composed exactly as ``python -m sandsim`` would (``+task=<t> init=<i>
planner=ours material=<m> seed=<s> sweeps=<n>``; tasks: gather from blob1 and sep2 from uniform),
records every executed sweep with the observed height maps before and after it, and then, for each
transition ``k`` of an episode, predicts ``after_k`` from ``before_k`` with

* the paper's push model (:func:`planners.push`);
* the adaptive :class:`planners.SweepModel` fitted to the ``j`` transitions before ``k`` of the same
  episode (``j = 0``: the prior only; ``j = 5``; ``j = 20``; only transitions with ``k >= j`` count).

It reports, per material and model, the median and mean over transitions of
``W1(h~_pred, h~_after)`` in mm (:func:`planners.metrics.emd_mm`). ``--save`` keeps the transitions
(so the fits can be re-run without the simulator with ``--load``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import HeightMap, Sweep, SweepModel, emd_mm, push  # noqa: E402
from planners.heightmap import Grid  # noqa: E402

TASKS = (("gather", "blob1"), ("sep2", "uniform"))
FITS = (0, 5, 20)


class _Recorder:
    def __init__(self):
        self.prev = None
        self.rows = []

    def on_start(self, ep, initial, target):
        self.prev = initial

    def on_step(self, ep, step, sweep, current, row, info):
        if sweep is not None:
            self.rows.append((self.prev.heights_m.copy(), sweep.start_m.copy(), sweep.end_m.copy(),
                              float(sweep.width_m), current.heights_m.copy()))
        self.prev = current

    def on_end(self, ep, summary):
        pass


def record(material: str, task: str, init: str, seed: int, sweeps: int, backend: str, volume: float | None):
    from hydra import compose, initialize_config_dir

    from sandsim.experiment.episode import build, run_episode

    overrides = [f"+task={task}", f"init={init}", "planner=ours", f"material={material}", f"seed={seed}",
                 f"sweeps={sweeps}", f"backend={backend}", "progress=false"]
    if volume:
        overrides.append(f"volume_m3={volume}")
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    ep = build(cfg)
    rec = _Recorder()
    ep.callbacks = list(ep.callbacks) + [rec]
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        run_episode(ep, out)
    g = ep.grid
    return rec.rows, (g.shape, g.resolution_m, g.origin_m)


def gaps(rows, grid_info) -> dict[str, list[float]]:
    shape, res, origin = grid_info
    grid = Grid(tuple(shape), float(res), tuple(origin))
    maps = [(HeightMap(b, grid), Sweep(s, e, w), HeightMap(a, grid)) for b, s, e, w, a in rows]
    out: dict[str, list[float]] = {"push": []}
    out.update({f"adaptive_{j}": [] for j in FITS})
    model = SweepModel()
    # the fit over a window of transitions is the argmin of their summed misfits (SweepModel.observe)
    misfits = [model.misfits(b, s, a) if not (b.is_empty or a.is_empty) else None for b, s, a in maps]
    for k, (before, sweep, after) in enumerate(maps):
        if misfits[k] is None:
            continue
        out["push"].append(emd_mm(push(before, sweep), after))
        for j in FITS:
            if k < j:
                continue
            window = [m for m in misfits[k - j:k] if m is not None]
            params = model.prior if not window else model.candidates[int(np.argmin(np.sum(window, axis=0)))]
            out[f"adaptive_{j}"].append(emd_mm(model.predict(before, sweep, params), after))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--materials", nargs="+", default=["sand", "gravel", "grit", "wood_chips"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--sweeps", type=int, default=30)
    ap.add_argument("--backend", default="sim")
    ap.add_argument("--volume", type=float, default=None, help="volume_m3 override (default: the config's)")
    ap.add_argument("--save", help="write the recorded transitions to this .npz")
    ap.add_argument("--load", help="read transitions from this .npz instead of running episodes")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    episodes = []   # (material, rows, grid_info)
    if args.load:
        z = np.load(args.load, allow_pickle=True)
        episodes = list(z["episodes"])
    else:
        for m in args.materials:
            for task, init in TASKS:
                for s in args.seeds:
                    rows, gi = record(m, task, init, s, args.sweeps, args.backend, args.volume)
                    episodes.append((m, rows, gi))
                    print(f"recorded {m} {task}/{init} seed {s}: {len(rows)} sweeps "
                          f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
        if args.save:
            arr = np.empty(len(episodes), dtype=object)
            arr[:] = episodes
            np.savez_compressed(args.save, episodes=arr)
    per_material: dict[str, dict[str, list[float]]] = {}
    for m, rows, gi in episodes:
        acc = per_material.setdefault(m, {})
        for k, v in gaps(rows, gi).items():
            acc.setdefault(k, []).extend(v)
    cols = ["push"] + [f"adaptive_{j}" for j in FITS]
    print("| material | transitions | " + " | ".join(f"{c} median / mean (mm)" for c in cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for m, acc in per_material.items():
        cells = [f"{np.median(acc[c]):.2f} / {np.mean(acc[c]):.2f} (n={len(acc[c])})" if acc.get(c) else "-"
                 for c in cols]
        print(f"| {m} | {len(acc['push'])} | " + " | ".join(cells) + " |")
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
