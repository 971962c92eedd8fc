#!/bin/bash
# SLURM template: a parameter sweep of one scene as a job array -- one task per line of a
# parameter file, each its own output directory OUT/task-K, then a job after all of them
# (afterok) that writes one page over all of them: `python -m parallel_gut report
# OUT/task-* --out OUT/report.md` (a comparison table of every task's results and each
# task's plots; parallel_gut/post/report.py).
#
# Usage (on the login node; this script submits the array and the report job):
#   PARAMS=jobs/sweep-example.txt jobs/sweep.sbatch hernia-moderate
#   PARAMS=my-sweep.txt NTASKS=16 MAX_PARALLEL=4 jobs/sweep.sbatch mesentery -log_view
# The parameter file: one task per line, the line's words are passed to `run` as they are
# (e.g. `--set contact.penalty_scale=2 --set geometry.tube.mesh_size_cm=0.3`; split at
# white space, no quoting, so no spaces inside a value); empty lines and lines starting
# with # are skipped and do not count. Task K (from 0) runs the K-th remaining line; the line
# is also written to OUT/task-K.args. Arguments after SCENE go to every task (before the
# line's, so a line's --set wins).
# Knobs (environment): PARAMS (the parameter file), OUT (default results/sweep-SCENE),
# NTASKS (ranks per task; default the header's), MAX_PARALLEL (array tasks at once, %N),
# TIME, VENV, SBATCH_ARGS (extra sbatch options for every job).
#SBATCH --job-name=pg-sweep
#SBATCH --ntasks=8
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%x-%A_%a.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
task_lines() { grep -v -e '^[[:space:]]*#' -e '^[[:space:]]*$' "$1" || true; }
if [ -n "${SWEEP_STEP:-}" ]; then   # inside a job of the sweep
  scene=${1:?scene}
  shift
  OUT=${OUT:?}
  if [ "$SWEEP_STEP" = report ]; then
    n=$(task_lines "$PARAMS" | wc -l)
    dirs=(); for ((k = 0; k < n; k++)); do dirs+=("$OUT/task-$k"); done
    exec "$VENV/bin/python" -m parallel_gut report "${dirs[@]}" --out "$OUT/report.md"
  fi
  k=${SLURM_ARRAY_TASK_ID:?not an array task}
  line=$(task_lines "$PARAMS" | sed -n "$((k + 1))p")
  read -ra params <<< "$line"
  printf '%s\n' "$line" > "$OUT/task-$k.args"
  export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}   # the JIT cache, per user
  exec srun "$VENV/bin/python" -m parallel_gut run "$scene" "$@" ${params[@]+"${params[@]}"} \
    --out "$OUT/task-$k"
fi

# Submission: the array over the parameter file, then the report job.
scene=${1:?usage: PARAMS=FILE jobs/sweep.sbatch SCENE [run arguments]}
PARAMS=${PARAMS:?PARAMS=FILE: the parameter file, one task per line}
[ -r "$PARAMS" ] || { echo "sweep: cannot read the parameter file $PARAMS" >&2; exit 2; }
n=$(task_lines "$PARAMS" | wc -l)
[ "$n" -gt 0 ] || { echo "sweep: no tasks in $PARAMS" >&2; exit 2; }
OUT=${OUT:-results/sweep-$scene}
mkdir -p "$OUT"
PARAMS=$(realpath "$PARAMS")
read -ra extra <<< "${SBATCH_ARGS:-}"
[ -n "${TIME:-}" ] && extra+=(--time="$TIME")
[ -n "${NTASKS:-}" ] && extra+=(--ntasks="$NTASKS")
array="0-$((n - 1))${MAX_PARALLEL:+%$MAX_PARALLEL}"
id=$(sbatch --parsable --array="$array" ${extra[@]+"${extra[@]}"} \
  --export=ALL,SWEEP_STEP=run,OUT="$OUT",PARAMS="$PARAMS" "$0" "$@")
report=$(sbatch --parsable --ntasks=1 --job-name=pg-sweep-report --time=00:20:00 \
  --dependency="afterok:$id" ${extra[@]+"${extra[@]}"} \
  --export=ALL,SWEEP_STEP=report,OUT="$OUT",PARAMS="$PARAMS" "$0" "$@")
echo "sweep: array $id ($n tasks of $PARAMS), report $report -> $OUT/report.md"
