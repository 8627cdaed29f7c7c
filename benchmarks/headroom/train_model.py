"""Train the learned sweep model (planners/learned_model.py) on simulated transitions.

    python benchmarks/headroom/train_model.py DATA.npz [DATA2.npz ...] [--out planners/models/sweep_mlp.npz]
        [--hidden 64 64] [--epochs 20] [--val-seeds 112 113 ...] [--drop-seeds ...] [--seed 0]

``DATA`` is what ``benchmarks/headroom/branch_data.py`` writes (several candidate sweeps from each
state) or a shard of ``python -m sandsim.dataset`` (``episode_*.npz``: the sweeps a planner chose).
Every transition ``(h, sweep, h')`` gives one training row per cell of
:func:`planners.learned_model.region`: the inputs :func:`~planners.learned_model.features` and the
target ``(h'_i - h_i) / HEIGHT_SCALE_M``. The network (tanh hidden layers, a linear output) is fitted by
Adam on the mean squared error, deterministically for one ``--seed``.

Transitions of the ``--val-seeds`` episodes are held out; for them the script prints the per-cell error
and, for the branched data, the *ranking regret*: over each state, the simulated EMD of the candidate
with the lowest predicted EMD minus the lowest simulated EMD (mm), for the learned model, the push model
and the sweep model with its prior, and the planner's own choice.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import Grid, HeightMap, Sweep, emd_mm, push  # noqa: E402
from planners.learned_model import DEFAULT_WEIGHTS, HEIGHT_SCALE_M, N_FEATURES, LearnedSweepModel, features  # noqa: E402
from planners.sweep_model import SweepModel  # noqa: E402


def load(paths) -> list[dict]:
    """Transitions from branch_data.py files or sandsim.dataset shards, as dicts with ``before``,
    ``after``, ``sweep``, ``seed``, ``state`` (a key shared by branches of one state) and, for branched
    data, ``target`` and ``emd_after_mm``."""
    out = []
    for n, path in enumerate(paths):
        with np.load(path) as z:
            grid = Grid(z["before" if "before" in z.files else "height_before"].shape[1:],
                        float(z["resolution_m"]), tuple(np.asarray(z["origin_m"], dtype=float)))
            w = float(z["width_m"] if "width_m" in z.files else z["sweep_width_m"])
            if "state" in z.files:          # branch_data.py
                for j in range(len(z["state"])):
                    i = int(z["state"][j])
                    out.append({"before": HeightMap(z["before"][i].astype(float), grid),
                                "after": HeightMap(z["after"][j].astype(float), grid),
                                "target": HeightMap(z["target"][i].astype(float), grid),
                                "sweep": Sweep(z["sweep_m"][j][:2], z["sweep_m"][j][2:], w),
                                "seed": int(z["seed"][i]), "state": (n, i), "emd_after_mm": float(z["emd_after_mm"][j]),
                                "is_ours": bool(z["is_ours"][j]), "step": int(z["step"][i])})
            else:                           # a sandsim.dataset shard
                for j in range(len(z["sweep_m"])):
                    out.append({"before": HeightMap(z["height_before"][j].astype(float), grid),
                                "after": HeightMap(z["height_after"][j].astype(float), grid),
                                "sweep": Sweep(z["sweep_m"][j][:2], z["sweep_m"][j][2:], w),
                                "seed": int(z["seed"]), "state": (n, j)})
    return out


def rows(transitions: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    X, y = [], []
    for t in transitions:
        if t["sweep"].length_m <= 0:
            continue
        cells, x = features(t["before"], t["sweep"])
        X.append(x)
        y.append((t["after"].heights_m.ravel()[cells] - t["before"].heights_m.ravel()[cells]) / HEIGHT_SCALE_M)
    return np.concatenate(X), np.concatenate(y)


def train(X: np.ndarray, y: np.ndarray, hidden=(64, 64), epochs: int = 30, batch: int = 1024, lr: float = 2e-3,
          seed: int = 0, log=print) -> dict:
    """Adam on the mean squared error; returns the parameters :class:`LearnedSweepModel` takes."""
    rng = np.random.default_rng(seed)
    mean, std = X.mean(0), X.std(0) + 1e-6
    Z = ((X - mean) / std).astype(np.float32)          # float32: twice as fast, the fit is no worse
    y = y.astype(np.float32)
    sizes = [N_FEATURES, *hidden, 1]
    P = {}
    for k in range(len(sizes) - 1):
        P[f"W{k}"] = rng.normal(0, 1 / np.sqrt(sizes[k]), (sizes[k], sizes[k + 1])).astype(np.float32)
        P[f"b{k}"] = np.zeros(sizes[k + 1], dtype=np.float32)
    m = {k: np.zeros_like(v) for k, v in P.items()}
    v2 = {k: np.zeros_like(v) for k, v in P.items()}
    nl, step = len(sizes) - 1, 0
    for ep in range(epochs):
        perm = rng.permutation(len(Z))
        rate = lr * 0.5 * (1 + np.cos(np.pi * ep / epochs))     # cosine decay
        total = 0.0
        for b in range(0, len(Z), batch):
            idx = perm[b:b + batch]
            acts = [Z[idx]]
            for k in range(nl):
                a = acts[-1] @ P[f"W{k}"] + P[f"b{k}"]
                acts.append(np.tanh(a) if k + 1 < nl else a)
            err = acts[-1][:, 0] - y[idx]
            total += float(err @ err)
            g = (np.float32(2 / len(idx)) * err)[:, None]
            step += 1
            for k in reversed(range(nl)):
                gW, gb = acts[k].T @ g, g.sum(0)
                if k:
                    g = (g @ P[f"W{k}"].T) * (1 - acts[k] ** 2)
                for key, grad in ((f"W{k}", gW), (f"b{k}", gb)):
                    m[key] = 0.9 * m[key] + 0.1 * grad
                    v2[key] = 0.999 * v2[key] + 0.001 * grad * grad
                    P[key] -= (rate * (m[key] / (1 - 0.9 ** step)) /
                               (np.sqrt(v2[key] / (1 - 0.999 ** step)) + 1e-8)).astype(np.float32)
        log(f"epoch {ep + 1}/{epochs}: train RMSE {np.sqrt(total / len(Z)) * HEIGHT_SCALE_M * 1e3:.3f} mm")
    return {**P, "mean": mean, "std": std}


def regret(transitions: list[dict], predictors: dict, steps=None) -> dict:
    """Mean ranking regret (mm) per predictor over the branched states of ``transitions``."""
    states: dict = {}
    for t in transitions:
        if "emd_after_mm" in t and (steps is None or t["step"] in steps):
            states.setdefault(t["state"], []).append(t)
    out = {name: [] for name in (*predictors, "planner's own")}
    for group in states.values():
        sim = np.array([t["emd_after_mm"] for t in group])
        for name, f in predictors.items():
            pred = [emd_mm(f(t["before"], t["sweep"]), t["target"]) for t in group]
            out[name].append(sim[int(np.argmin(pred))] - sim.min())
        out["planner's own"].append(sim[[t["is_ours"] for t in group].index(True)] - sim.min())
    return {k: (float(np.mean(v)) if v else float("nan"), len(v)) for k, v in out.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="+")
    ap.add_argument("--out", default=str(DEFAULT_WEIGHTS))
    ap.add_argument("--hidden", nargs="+", type=int, default=[64, 64])
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--val-seeds", nargs="*", type=int, default=[])
    ap.add_argument("--drop-seeds", nargs="*", type=int, default=[], help="episodes not used at all")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for p in args.data:
        if not Path(p).is_file():
            print(f"train_model: no data file {p}", file=sys.stderr)
            return 2
    if args.epochs < 1 or min(args.hidden) < 1:
        print("train_model: --epochs and --hidden must be positive", file=sys.stderr)
        return 2
    t0 = time.time()
    data = [t for t in load(args.data) if t["seed"] not in set(args.drop_seeds)]
    val = [t for t in data if t["seed"] in set(args.val_seeds)]
    fit = [t for t in data if t["seed"] not in set(args.val_seeds)]
    X, y = rows(fit)
    print(f"{len(fit)} transitions ({len(X)} cells) to fit, {len(val)} held out; {time.time() - t0:.0f} s to load")
    params = train(X, y, tuple(args.hidden), args.epochs, seed=args.seed)
    model = LearnedSweepModel(params)
    model.save(args.out)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1e3:.0f} kB) after {time.time() - t0:.0f} s")
    if val:
        Xv, yv = rows(val)
        rmse = np.sqrt(np.mean((model.forward(Xv) - yv) ** 2)) * HEIGHT_SCALE_M * 1e3
        sm = SweepModel(adaptive=False)
        err = {"push": [], "sweep model (prior)": []}
        for t in val:
            if t["sweep"].length_m > 0:
                cells, _ = features(t["before"], t["sweep"])
                obs = t["after"].heights_m.ravel()[cells]
                err["push"].append(push(t["before"], t["sweep"]).heights_m.ravel()[cells] - obs)
                err["sweep model (prior)"].append(sm.predict(t["before"], t["sweep"]).heights_m.ravel()[cells] - obs)
        others = ", ".join(f"{k} {np.sqrt(np.mean(np.concatenate(v) ** 2)) * 1e3:.3f}" for k, v in err.items())
        print(f"held out: per-cell RMSE {rmse:.3f} mm (unchanged map: {np.sqrt(np.mean(yv ** 2)) * HEIGHT_SCALE_M * 1e3:.3f}, "
              f"{others})")
        preds = {"learned": LearnedSweepModel(args.out).predict, "push": push, "sweep model (prior)": sm.predict}
        for label, steps in (("steps 0-2", range(3)), ("steps 3-9", range(3, 10)), ("steps 10+", range(10, 1000))):
            res = regret(val, preds, set(steps))
            if next(iter(res.values()))[1]:
                print(f"  mean ranking regret, {label}: " + ", ".join(f"{k} {r:.2f}" for k, (r, n) in res.items())
                      + f" mm over {next(iter(res.values()))[1]} states")
    return 0


if __name__ == "__main__":
    sys.exit(main())
