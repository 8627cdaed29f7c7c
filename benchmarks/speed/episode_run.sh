#!/usr/bin/env bash
# One default letter episode (python -m sandsim +task=letter planner=ours backend=sim, Rerun on) as a
# whole process, run in the checkout REPO (default: this one) with PYTHON (default: .venv/bin/python of
# this checkout), for paired whole-process timings of two commits with farm-bench:
#   farm-bench -n 3 --warmup 0 --vs "benchmarks/speed/episode_run.sh --fresh OLD" -- benchmarks/speed/episode_run.sh --fresh NEW
#   farm-bench -n 3 --warmup 1 --vs "benchmarks/speed/episode_run.sh OLD" -- benchmarks/speed/episode_run.sh NEW
# --fresh: a first run after a fresh install (an empty Taichi offline cache and pile cache of its own,
# in a temporary folder); without it the user's caches as they are. Outputs go to a temporary folder,
# removed at the end.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
fresh=0
if [ "${1:-}" = "--fresh" ]; then fresh=1; shift; fi
repo=${1:-$here}
python=${PYTHON:-$here/.venv/bin/python}
t=$(mktemp -d "${TMPDIR:-/tmp}/episode_run_XXXXXX")
trap 'rm -rf "$t"' EXIT
if [ "$fresh" = 1 ]; then
  export TI_OFFLINE_CACHE_FILE_PATH=$t/taichi_cache SANDSIM_CACHE_DIR=$t/sandsim_cache
fi
cd "$repo"
"$python" -m sandsim +task=letter planner=ours backend=sim progress=false "hydra.run.dir=$t/run"
