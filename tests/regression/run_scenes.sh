#!/usr/bin/env bash
# Run every built-in scene of the checkout REPO into OUT/<ranks>/<scene>, so that two
# checkouts (before and after a refactor) can be compared with compare_runs.py:
#   tests/regression/run_scenes.sh /path/to/old-checkout /tmp/before
#   tests/regression/run_scenes.sh .                    /tmp/after
#   .venv/bin/python tests/regression/compare_runs.py /tmp/before /tmp/after
# Both checkouts use this checkout's .venv (PYTHONPATH selects the code) and the same mesh
# cache (MESHES, default this checkout's meshes/), so the comparison is on the same mesh.
# SCENES and RANKS select a subset, e.g. SCENES="mesentery hertz" RANKS="1 2".
set -euo pipefail
repo=$(cd "$1" && pwd); out=$2
here=$(cd "$(dirname "$0")/../.." && pwd)
py=${PY:-$here/.venv/bin/python}
scenes=${SCENES:-"ep-cable ep-tube mechanics-activation hertz mesentery unconfined hernia-moderate hernia-severe adhesion"}
ranks=${RANKS:-"1 2"}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 PYTHONPATH=$repo
mkdir -p "$out"
for n in $ranks; do
  for scene in $scenes; do
    dir=$out/$n/$scene
    rm -rf "$dir"
    echo "== $n rank(s): $scene" >&2
    (cd "$repo" && mpirun -n "$n" "$py" -m parallel_gut "$scene" --out "$dir") > "$out/$n-$scene.log" 2>&1 \
      || { echo "FAILED: $scene on $n rank(s), see $out/$n-$scene.log" >&2; exit 1; }
  done
done
