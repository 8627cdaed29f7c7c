"""Build the record of ``benchmarks/oracle/bench_oracle.py`` runs against issue 12's study.

    python benchmarks/oracle/make_record.py OUT [OUT_TRAP ...] [--study benchmarks/lookahead/runs.csv]
        [--record benchmarks/oracle]

For every ``OUT/<task>_s<seed>/`` episode (``summary.json``, ``metrics.csv``, ``oracle.jsonl``) it
writes ``runs.csv`` (one row per episode: the oracle's final EMD, the command that re-runs it, and
the final EMD of OURS and LOOKAHEAD on the same task and seed from the study's ``runs.csv``) and
prints a Markdown table per task and value:

* the median final EMD over the seeds, beside OURS's and LOOKAHEAD's on the same seeds;
* the sweep at which the oracle's median curve first reaches OURS's median final EMD over all of
  the study's seeds (issue 12's second criterion);
* the per-sweep regret of OURS's choice, ``W1(OURS's outcome) - min_k W1(outcome_k)`` over the
  executed candidates (mm), median and mean, and how often the oracle kept OURS's choice.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

#: conf/la_task bundle -> (task, init) as the study's runs.csv names them
TASKS = {"gather_uniform": ("gather", "uniform"), "gather_blob4": ("gather", "blob4"),
         "sep2_blob1": ("sep2", "blob1"), "sep4_uniform": ("sep4", "uniform")}


def study_finals(path: Path) -> dict:
    """``{(task, init, planner): {seed: final EMD (mm)}}`` for sand."""
    out: dict = defaultdict(dict)
    with path.open() as f:
        for r in csv.DictReader(f):
            if r["material"] == "sand":
                out[(r["task"], r["init"], r["planner"])][int(r["seed"])] = float(r["final_emd_mm"])
    return out


def step_value(steps: list[dict]) -> str:
    """What the oracle minimised. Logs written before the ``value`` field: ``emd+trap`` where a chosen
    value differs from its EMD (the wall-band term was added), else ``emd``."""
    if "value" in steps[0]:
        return steps[0]["value"]
    return "emd+trap" if any(v != e for st in steps for v, e in zip(st["value_mm"], st["emd_mm"])) else "emd"


def episodes(root: Path):
    for summary in sorted(root.glob("*_s*/summary.json")):
        folder = summary.parent
        bundle, _, seed = folder.name.rpartition("_s")
        if bundle not in TASKS:
            continue
        steps = [json.loads(line) for line in (folder / "oracle.jsonl").read_text().splitlines() if line]
        with (folder / "metrics.csv").open() as f:
            curve = np.array([float(r["emd_mm"]) for r in csv.DictReader(f)])
        yield bundle, int(seed), json.loads(summary.read_text()), steps, curve


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="+", help="bench_oracle.py --out folders")
    ap.add_argument("--study", default="benchmarks/lookahead/runs.csv", help="issue 12's study record")
    ap.add_argument("--record", default="benchmarks/oracle", help="where runs.csv goes")
    args = ap.parse_args(argv)
    ref = study_finals(Path(args.study))
    groups: dict = defaultdict(list)
    rows = []
    for root in map(Path, args.out):
        for bundle, seed, summary, steps, curve in episodes(root):
            value, k, rollout = step_value(steps), len(steps[0]["picks"]), int(steps[0].get("rollout", 0))
            label = f"{value}, rollout {rollout}" if rollout else value
            task, init = TASKS[bundle]
            groups[(bundle, label)].append((seed, summary, steps, curve))
            rows.append({"task": task, "init": init, "seed": seed, "value": label, "k": k,
                         "initial_emd_mm": f"{summary['initial_emd_mm']:.9f}",
                         "final_emd_mm": f"{summary['final_emd_mm']:.9f}",
                         "ours_final_emd_mm": ref[(task, init, "ours")].get(seed, ""),
                         "lookahead_final_emd_mm": ref[(task, init, "lookahead")].get(seed, ""),
                         "command": f"python benchmarks/oracle/bench_oracle.py --task {bundle} --seeds {seed} "
                                    f"--k {k} --value {value} --rollout {rollout} --out OUT"})
    if not rows:
        print(f"no bench_oracle.py episodes under {', '.join(args.out)}", file=sys.stderr)
        return 1
    record = Path(args.record)
    record.mkdir(parents=True, exist_ok=True)
    tmp = record / "runs.csv.tmp"
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(record / "runs.csv")
    print("| task | value | seeds | oracle, per seed (mm) | oracle median | OURS median, same seeds | "
          "LOOKAHEAD median, same seeds | oracle vs OURS | lower than OURS on | OURS's median final EMD "
          "(all study seeds) reached at | regret of OURS's choice per sweep, median / mean (mm) | "
          "OURS's choice kept |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (bundle, value), eps in sorted(groups.items()):
        task, init = TASKS[bundle]
        eps.sort(key=lambda e: e[0])
        seeds = [e[0] for e in eps]
        final = np.array([e[1]["final_emd_mm"] for e in eps])
        ours = np.array([ref[(task, init, "ours")][s] for s in seeds])
        la = np.array([ref[(task, init, "lookahead")][s] for s in seeds])
        ours_all = float(np.median(list(ref[(task, init, "ours")].values())))
        n = min(len(e[3]) for e in eps)
        median_curve = np.median(np.stack([e[3][:n] for e in eps]), axis=0)
        hit = np.flatnonzero(median_curve <= ours_all)
        reached = f"sweep {hit[0]} of {n - 1}" if hit.size else f"not within {n - 1}"
        regret = np.array([st["ours_emd_mm"] - min(st["emd_mm"]) for e in eps for st in e[2]])
        kept = sum(st["chosen"] == st["picks"][0] for e in eps for st in e[2])
        print(f"| {bundle} | {value} | {','.join(map(str, seeds))} | {' / '.join(f'{x:.2f}' for x in final)} | "
              f"{np.median(final):.2f} | {np.median(ours):.2f} | {np.median(la):.2f} | "
              f"{100 * (np.median(final) / np.median(ours) - 1):+.1f} % | {int(np.sum(final < ours))} of {len(final)} | "
              f"{reached} ({ours_all:.2f} mm) | {np.median(regret):.2f} / {np.mean(regret):.2f} | "
              f"{kept} of {regret.size} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
