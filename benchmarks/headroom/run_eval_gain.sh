#!/usr/bin/env bash
# The held-out rows of the transport-gain proxy (planner.proxy=gain, switching to the paper's proxy once
# GAIN_OVERLAP of the material is in place): the record's seeds 0-9 and targets, sand, the paper's
# budgets, at the current simulator defaults, as resumable Hydra multiruns (run it again to finish what
# is missing; PYTHON=.venv/bin/python picks the interpreter). Then:
#   python benchmarks/headroom/make_record.py OUT
set -euo pipefail
OUT=${1:-outputs/headroom/eval_gain}
# G: the planner's overrides (G= for planner=ours as it ships); N: the runs' folder prefix (make_record.py
# labels the rows by it: gain, pick, margin)
G=${G-"planner.proxy=gain planner.gain_overlap=${GAIN_OVERLAP:-0.65} planner.gain_stall_sweeps=0"}
N=${N:-gain}
export SANDSIM_TAICHI_THREADS=1
run() {  # name, seeds, then the overrides
  local name=$1 seeds=$2; shift 2
  "${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 "$@" "seed=$seeds" backend=sim \
    progress=false rerun.enabled=false hydra.sweep.dir="$OUT/$name"
}
# the marks: sep2 from blob1 and sep4 from uniform; gather from uniform not hurt
run ${N}_sep2_blob1 'range(10)' +experiment=table2 task=sep2 init=blob1 planner=ours $G
run ${N}_sep4_uniform 'range(10)' +experiment=table2 task=sep4 init=uniform planner=ours $G
run ${N}_gather_uniform 'range(10)' +experiment=table1 init=uniform planner=ours $G
# the rows today's default lost (Table II's 3 seeds; wood chips' 5)
if [ -z "${2:-}" ]; then   # (with --table2 or --rest the grid below runs them)
  run ${N}_sep2_blob2_table2 'range(3)' +experiment=table2 task=sep2 init=blob2 planner=ours $G
  run ${N}_sep4_blob1_table2 'range(3)' +experiment=table2 task=sep4 init=blob1 planner=ours $G
fi
"${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=la_materials \
  +la_task=sep2_blob1 material=wood_chips planner=ours $G 'seed=range(5)' backend=sim progress=false \
  rerun.enabled=false hydra.sweep.dir="$OUT/${N}_materials_sep2_wood_chips"
# Table II's whole grid (3 seeds a row, as the record), only with --table2 or --rest
if [ "${2:-}" = "--table2" ] || [ "${2:-}" = "--rest" ]; then
  "${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=table2 planner=ours $G \
    backend=sim progress=false rerun.enabled=false hydra.sweep.dir="$OUT/${N}_table2"
fi
# the rest of the rows (2026-12-22, after the above): Table I's other inits, the six letters, and
# gravel, grit and wood chips on both tasks (la_materials, 5 seeds), only with --rest
if [ "${2:-}" = "--rest" ]; then
  for init in blob1 blob2 blob4 gaussian; do
    run "${N}_gather_$init" 'range(10)' +experiment=table1 init=$init planner=ours $G
  done
  "${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=letters planner=ours $G \
    backend=sim progress=false rerun.enabled=false hydra.sweep.dir="$OUT/${N}_letters"
  "${PYTHON:-python}" -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +experiment=la_materials planner=ours $G \
    backend=sim progress=false rerun.enabled=false hydra.sweep.dir="$OUT/${N}_materials"
fi
