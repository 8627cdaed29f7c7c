#!/bin/bash
# The simulator levelling study (issue 13): +experiment=sim_1m (LEVEL over 1 m x 1 m from blob4 and
# gaussian, 5.5 litres of sand, the grading blade, the area-scaled budgets: 200 / 120 sweeps) for OURS,
# MAX-OT and DIFF-MAP x seeds 0-4, two jobs at a time. Resumable: run it again with the same OUT and only
# the runs without a result are redone. Then: python -m sandsim.report "$OUT" --out benchmarks/levelling
#   usage: bash benchmarks/levelling/run_level_study.sh [OUT]   (default outputs/level_sim)
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:-outputs/level_sim}
PY=${PYTHON:-.venv/bin/python}
export SANDSIM_TAICHI_THREADS=1
for p in ours max_ot diff_map; do
  extra=()
  # MAX-OT's full transport problem takes POT 9 s a sweep at 2500 cells; the stencil's plan is within 0.1 % of W1
  [ "$p" != diff_map ] && extra=(planner.solver=stencil)
  "$PY" -m sandsim -m +experiment=sim_1m planner=$p "${extra[@]}" rerun.enabled=false progress=false \
     hydra/launcher=joblib hydra.launcher.n_jobs=2 hydra.sweep.dir="$OUT/$p"
done
