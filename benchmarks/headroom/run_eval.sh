#!/usr/bin/env bash
# Issue 25's held-out evaluation: the reproduction record's seeds 0-9 and targets, sand, the paper's
# budgets, at the current defaults (blade 2 mm beside a wall; planner=ours with the wall rule), as
# resumable Hydra multiruns (run it again to finish what is missing; PYTHON=.venv/bin/python picks the
# interpreter). Then:
#   python benchmarks/headroom/make_record.py OUT
set -euo pipefail
OUT=${1:-outputs/headroom/eval}   # then --lookahead to add LOOKAHEAD's rows
export SANDSIM_TAICHI_THREADS=1
run() {  # name, then the overrides
  local name=$1; shift
  "${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 "$@" 'seed=range(10)' backend=sim \
    progress=false rerun.enabled=false hydra.sweep.dir="$OUT/$name"
}
# the shipped default
run ours_gather_uniform +experiment=table1 init=uniform planner=ours
run ours_sep2_blob1 +experiment=table2 task=sep2 init=blob1 planner=ours
run ours_sep4_uniform +experiment=table2 task=sep4 init=uniform planner=ours
# the simulator's share of the gain: OURS without the wall rule at the new clearance
run ours_norule_gather_uniform +experiment=table1 init=uniform planner=ours planner.along_walls_m=0
run ours_norule_sep4_uniform +experiment=table2 task=sep4 init=uniform planner=ours planner.along_walls_m=0
# other rows, no worse than 2 %
run ours_gather_blob4 +experiment=table1 init=blob4 planner=ours
run ours_gather_blob1 +experiment=table1 init=blob1 planner=ours
run ours_gather_blob2 +experiment=table1 init=blob2 planner=ours
run ours_gather_gaussian +experiment=table1 init=gaussian planner=ours
# Table II's whole grid (3 seeds a row, as the record), OURS only
"${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=table2 planner=ours \
  backend=sim progress=false rerun.enabled=false hydra.sweep.dir="$OUT/ours_table2"
# LOOKAHEAD (its OURS with the wall rule) on the separation rows, when there is time (--lookahead)
if [ "${2:-}" = "--lookahead" ]; then
  run lookahead_sep2_blob1 +experiment=table2 task=sep2 init=blob1 planner=lookahead
  run lookahead_sep4_uniform +experiment=table2 task=sep4 init=uniform planner=lookahead
fi
# gravel, grit and wood chips (no material setting reaches the planner): sep2 from blob1 and gather
# from uniform, seeds 0-4 (issue 12's la_materials grid, OURS only)
"${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=la_materials planner=ours \
  backend=sim progress=false rerun.enabled=false hydra.sweep.dir="$OUT/ours_materials"
# the six letters from blob1, seed 0 (the letters preset, OURS only)
"${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=letters planner=ours \
  backend=sim progress=false rerun.enabled=false hydra.sweep.dir="$OUT/ours_letters"
