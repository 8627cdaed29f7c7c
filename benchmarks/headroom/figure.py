"""The headroom record's picture: final height maps of the record's OURS and today's default, side by side.

    python benchmarks/headroom/figure.py RECORD_RUN NEW_RUN OUT.png

``RECORD_RUN`` is a run folder of the reproduction archive (``benchmarks/reproduction/study_runs.tar.xz``),
``NEW_RUN`` the same episode at today's defaults (``run_eval.sh``); each panel shows the final
heights (mm, on a power-0.35 colour scale so that thin layers show) with the target's outline and the
outer cell ring framed, and its final EMD and ring share.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.headroom.measure import ring_mask  # noqa: E402


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 3:
        print("figure.py: error: usage: figure.py RECORD_RUN NEW_RUN OUT.png", file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import PowerNorm

    runs = [Path(argv[0]), Path(argv[1])]
    titles = ["record's OURS (blade 1 cm off the walls)", "today's planner=ours (2 mm, wall rule)"]
    maps = []
    for run in runs:
        with np.load(run / "heightmaps.npz") as z:
            maps.append((np.clip(z["final"], 0, None) * 1000, z["target"] > 0))
    vmax = max(m.max() for m, _ in maps)
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 4.0), constrained_layout=True)
    for ax, run, (h, tgt), title in zip(axes, runs, maps, titles):
        s = json.loads((run / "summary.json").read_text())
        ring = h[ring_mask(h.shape)].sum() / h.sum()
        im = ax.imshow(h.T, origin="lower", cmap="viridis", norm=PowerNorm(0.35, vmin=0, vmax=vmax),
                       extent=(0, 0.5, 0, 0.5))
        ax.contour(np.linspace(0.01, 0.49, h.shape[0]), np.linspace(0.01, 0.49, h.shape[1]), tgt.T.astype(float),
                   levels=[0.5], colors="white", linewidths=1.0)
        ax.add_patch(plt.Rectangle((0.02, 0.02), 0.46, 0.46, fill=False, ec="red", lw=0.8, ls="--"))
        ax.set_title(f"{title}\nfinal EMD {s['final_emd_mm']:.1f} mm, ring {100 * ring:.1f} %", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.colorbar(im, ax=axes, label="final height (mm)", shrink=0.85)
    fig.suptitle(f"gather from uniform, seed {s['seed']}: white the target, outside the red frame the ring", fontsize=9)
    fig.savefig(argv[2], dpi=90)
    return 0


if __name__ == "__main__":
    sys.exit(main())
