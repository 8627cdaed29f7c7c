#!/usr/bin/env bash
# Issue 12's study: LOOKAHEAD against shipped OURS on the simulator, three resumable multiruns
# (conf/experiment/la_sand.yaml, la_letters.yaml, la_materials.yaml), run by the reproduction study's
# driver (two one-thread jobs at a time; a re-run with the same OUT finishes only what is missing):
#   bash benchmarks/lookahead/run_study.sh [OUT]        # OUT defaults to outputs/lookahead
#   python benchmarks/lookahead/make_record.py OUT      # runs.csv and the per-task tables
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
PRESETS="${PRESETS:-la_sand la_letters la_materials}" exec bash "$here/../reproduction/run_study.sh" \
    "${1:-outputs/lookahead}"
