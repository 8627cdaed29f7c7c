"""Per-sweep trace of one episode: what each sweep did to the wall ring and the loose grains.

    python benchmarks/headroom/trace.py OUT.jsonl -- <episode overrides, as for python -m sandsim>

Runs the episode the overrides describe (through :func:`sandsim.experiment.episode.build`, so exactly the episode
``python -m sandsim`` runs) with a callback that writes, per sweep, one JSON line: the sweep (start,
end, as planned), the EMD, and the share of the material in the outer cell ring and in cells under
1 mm before and after it (:mod:`benchmarks.headroom.measure`'s definitions). The run folder goes to a
temporary directory unless ``hydra.run.dir``-like ``--run-dir`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.headroom.measure import STRAY_M, ring_mask  # noqa: E402
from sandsim.experiment.episode import EpisodeCallback  # noqa: E402


def shares(h: np.ndarray) -> tuple[float, float]:
    """``(ring share, stray share)`` of a height map's material."""
    h = np.clip(h, 0, None)
    tot = h.sum()
    if tot <= 0:
        return 0.0, 0.0
    return float(h[ring_mask(h.shape)].sum() / tot), float(h[h < STRAY_M].sum() / tot)


class Trace(EpisodeCallback):
    def __init__(self, path: Path):
        self.path = path
        self.f = None
        self.prev = None

    def on_start(self, ep, initial, target):
        self.f = open(self.path, "w", encoding="utf-8")
        self.prev = shares(initial.heights_m)
        self.target = target.normalised()

    def on_step(self, ep, step, sweep, current, row, info):
        now = shares(current.heights_m)
        self.f.write(json.dumps({"step": step, "start_m": [float(v) for v in sweep.start_m],
                                 "end_m": [float(v) for v in sweep.end_m], "emd_mm": row["emd_mm"],
                                 "ring_before": self.prev[0], "ring_after": now[0],
                                 "stray_before": self.prev[1], "stray_after": now[1],
                                 "overlap_after": float(np.minimum(current.normalised(), self.target).sum()),
                                 "meta": {k: v for k, v in sweep.meta.items() if isinstance(v, (int, float, str))}})
                     + "\n")
        self.f.flush()
        self.prev = now

    def on_end(self, ep, summary):
        if self.f:
            self.f.close()


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" not in argv:
        print("trace.py: error: usage: trace.py OUT.jsonl [--run-dir DIR] -- <overrides>", file=sys.stderr)
        return 2
    k = argv.index("--")
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--run-dir", type=Path)
    ap.add_argument("--variant", help="a planner variant of benchmarks/headroom/variants.py, NAME[:k=v,...]")
    a = ap.parse_args(argv[:k])
    overrides = argv[k + 1:]
    from hydra import compose, initialize_config_dir

    from sandsim.experiment.episode import build, run_episode
    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=overrides)
    ep = build(cfg)
    if a.variant:
        from benchmarks.headroom.variants import make
        ep.planner = make(a.variant, ep.planner)
    ep.callbacks = [*ep.callbacks, Trace(a.out)]
    run_dir = a.run_dir or Path(tempfile.mkdtemp(prefix="trace_"))
    run_dir.mkdir(parents=True, exist_ok=True)
    variant = f" --variant {a.variant}" if a.variant else ""
    (run_dir / "command.txt").write_text(f"python benchmarks/headroom/trace.py OUT.jsonl{variant} -- {' '.join(overrides)}\n")
    from omegaconf import OmegaConf
    s = run_episode(ep, run_dir, OmegaConf.to_container(cfg, resolve=True))
    print(f"{s['final_emd_mm']:.2f} mm ({s['emd_ratio']:.3f}) -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
