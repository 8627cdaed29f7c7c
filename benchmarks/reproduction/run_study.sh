#!/usr/bin/env bash
# The reproduction study (benchmarks/reproduction/README.md): the paper's Tables I and II, its letters
# and its hardware protocol on four materials, all on backend=sim, as four resumable multiruns.
#   bash benchmarks/reproduction/run_study.sh [OUT]        # OUT defaults to outputs/reproduction
# Run it again with the same OUT after an interruption: finished jobs are skipped (summary.json),
# the rest run. Two one-thread jobs at a time on a 2-core machine (results do not depend on the thread
# count: the solver is bit-identical on 1 and 2 threads). Then:
#   python -m sandsim.report OUT/<table1|table2|letters|materials>
#   python benchmarks/reproduction/make_record.py OUT       # runs.csv, figures and tables of the record
set -euo pipefail
OUT="${1:-outputs/reproduction}"
PY="${PYTHON:-python}"
export SANDSIM_TAICHI_THREADS=1
mkdir -p "$OUT"
commit="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
if [ -f "$OUT/commit" ] && [ "$(cat "$OUT/commit")" != "$commit" ]; then
  echo "run_study: warning: $OUT was started at commit $(cat "$OUT/commit"), this checkout is $commit" >&2
fi
[ -f "$OUT/commit" ] || echo "$commit" > "$OUT/commit"
for preset in ${PRESETS:-table1 letters table2 materials}; do
  echo "== $preset start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$OUT/study.log"
  "$PY" -m sandsim -m "+experiment=$preset" backend=sim hydra/launcher=joblib hydra.launcher.n_jobs=2 \
      progress=false rerun.enabled=false "hydra.sweep.dir=$OUT/$preset" 2>&1 | tee -a "$OUT/$preset.log" \
      | grep -E "multirun|error|refused:|failed:|unfinished:" || true
  echo "== $preset end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$OUT/study.log"
done
