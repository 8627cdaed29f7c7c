"""Paired tuning table: per row and setting the final EMD per seed beside the setting ``default`` of
the same row on the same seeds.

    python benchmarks/headroom/paired.py ROOT [--md OUT.md]

``ROOT/<row>/<setting>/base/s<seed>/summary.json`` is the layout of one ``study.py ROOT/<row>/<setting>
--variants base`` per row and setting (the setting given as episode overrides).
"""

from __future__ import annotations

import argparse
import json
import statistics as st
import sys
from pathlib import Path


def table(root: Path) -> str:
    rows: dict = {}
    for f in sorted(root.glob("*/*/base/s*/summary.json")):
        seed = int(f.parent.name[1:])
        setting, row = f.parents[2].name, f.parents[3].name
        rows.setdefault(row, {}).setdefault(setting, {})[seed] = json.loads(f.read_text())["final_emd_mm"]
    out = ["| row | setting | seeds | final EMD per seed (mm) | median | default, same seeds | lower on |",
           "|---|---|---|---|---|---|---|"]
    for row, settings in rows.items():
        base = settings.get("default", {})
        for name, d in settings.items():
            seeds = sorted(d)
            med = st.median(d.values())
            paired = [s for s in seeds if s in base]
            cmp = ""
            if name != "default" and len(paired) == len(seeds):
                bm = st.median(base[s] for s in seeds)
                cmp = f"{bm:.2f} ({100 * (med / bm - 1):+.1f} %)"
            low = f"{sum(d[s] < base[s] for s in paired)} of {len(paired)}" if name != "default" else ""
            out.append(f"| {row} | {name} | {','.join(map(str, seeds))} | {' / '.join(f'{d[s]:.2f}' for s in seeds)} | "
                       f"{med:.2f} | {cmp} | {low} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--md", type=Path)
    a = ap.parse_args(argv)
    text = table(a.root)
    print(text, end="")
    if a.md:
        a.md.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
