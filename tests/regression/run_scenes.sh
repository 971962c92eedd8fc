#!/usr/bin/env bash
# Run every built-in scene of the checkout REPO into OUT/<ranks>/<scene>, so that two
# checkouts (before and after a refactor) can be compared with compare_runs.py:
#   tests/regression/run_scenes.sh /path/to/old-checkout /tmp/before
#   tests/regression/run_scenes.sh .                    /tmp/after
#   .venv/bin/python tests/regression/compare_runs.py /tmp/before /tmp/after
# Both use this checkout's .venv (PYTHONPATH selects the code). For a comparison on the same
# mesh, both read a copy of one mesh cache (MESHES, default this checkout's meshes/) in
# OUT/meshes (warm-ups are stored beside it, in OUT/checkpoints); a cached mesh file records
# the partition it was written on, and PT-Scotch partitions differently from run to run
# unless it runs single-threaded (SCOTCH_PTHREAD_NUMBER=1, set here).
# SCENES and RANKS select a subset, e.g. SCENES="mesentery hertz" RANKS="1 2"; ARGS adds
# options to every run, e.g. ARGS="--set time.end_time_s=180" (the first 10 s of the window).
set -euo pipefail
repo=$(cd "$1" && pwd); out=$2
here=$(cd "$(dirname "$0")/../.." && pwd)
py=${PY:-$here/.venv/bin/python}
scenes=${SCENES:-"ep-cable ep-tube mechanics-activation hertz mesentery unconfined hernia-moderate hernia-severe adhesion"}
ranks=${RANKS:-"1 2"}
mkdir -p "$out"
out=$(cd "$out" && pwd)
if [ ! -d "$out/meshes" ]; then
  cp -r "${MESHES:-$here/meshes}" "$out/meshes"
fi
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 PYTHONPATH=$repo
export PARALLEL_GUT_MESH_DIR=$out/meshes SCOTCH_PTHREAD_NUMBER=1
for n in $ranks; do
  for scene in $scenes; do
    dir=$out/$n/$scene
    rm -rf "$dir"
    echo "== $n rank(s): $scene" >&2
    (cd "$repo" && mpirun -n "$n" -x PYTHONPATH -x PARALLEL_GUT_MESH_DIR -x SCOTCH_PTHREAD_NUMBER \
       "$py" -m parallel_gut "$scene" ${ARGS:-} --out "$dir") > "$out/$n-$scene.log" 2>&1 \
      || { echo "FAILED: $scene on $n rank(s), see $out/$n-$scene.log" >&2; exit 1; }
  done
done
