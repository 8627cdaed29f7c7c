#!/usr/bin/env bash
# The learned sweep model (planners/learned_model.py) from scratch: the branching data of the three
# rounds (benchmarks/headroom/branch_data.py; each resumable: a finished seed is kept), then the fit.
# Hours on 2 cores; the data it writes is committed in benchmarks/headroom/model_data/, so
#   bash benchmarks/headroom/build_model.sh --fit
# only refits the shipped weights from it (about 3 minutes; bit-identical to planners/models/sweep_mlp.npz).
# PYTHON=.venv/bin/python picks the interpreter; DATA= where the data goes.
set -euo pipefail
PY=${PYTHON:-python}
DATA=${DATA:-benchmarks/headroom/model_data}
OUT=${OUT:-planners/models/sweep_mlp.npz}
SEP2=(+experiment=table2 task=sep2 init=blob1 planner=ours)
branch() { "$PY" benchmarks/headroom/branch_data.py "$@"; }
if [ "${1:-}" != "--fit" ]; then
  mkdir -p "$DATA"
  # round 1: the first 6 sweeps of sep2, following the best simulated candidate (the oracle's path)
  branch "$DATA/sand_sep2_b1_100.npz" --seeds 100 101 102 103 104 --steps 6 --follow best -- "${SEP2[@]}"
  branch "$DATA/sand_sep2_b1_112.npz" --seeds 112 113 114 115 116 --steps 6 --follow best -- "${SEP2[@]}"
  # round 2: sweeps 6-28 of the shipped planner's own episodes, every second one branched
  for s in 130 140; do
    branch "$DATA/late_sand_sep2_b1_$s.npz" --seeds $(seq $s $((s + 6))) --steps 30 --follow ours --branch-from 6 \
      --every 2 -- "${SEP2[@]}"
  done
  # m1: the fit of rounds 1-2 (its weights, m1.npz, are kept with the data: round 3 follows its choices)
  # round 3 (DAgger): the states m1's own choices lead to
  for s in 150 160; do
    branch "$DATA/dag_sand_sep2_b1_$s.npz" --seeds $(seq $s $((s + 4))) --steps 30 --follow ours --branch-from 8 \
      --every 2 --variant "pick:model=learned,k=10,steps=0,weights=$DATA/m1.npz" -- "${SEP2[@]}"
  done
fi
"$PY" benchmarks/headroom/train_model.py "$DATA"/sand_sep2_b1_100.npz "$DATA"/sand_sep2_b1_112.npz \
  "$DATA"/late_sand_sep2_b1_130.npz "$DATA"/late_sand_sep2_b1_140.npz "$DATA"/dag_sand_sep2_b1_150.npz \
  "$DATA"/dag_sand_sep2_b1_160.npz --val-seeds 104 116 130 140 150 160 --drop-seeds 154 164 --epochs 15 --out "$OUT"
