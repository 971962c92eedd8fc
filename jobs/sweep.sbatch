#!/bin/bash
# SLURM template: a parameter sweep of one scene as a job array -- a prepare job (the common
# mesh, EP warm-up and compiled forms, once), one task per line of a parameter file after
# it, each its own output directory OUT/task-K, then a job after all of them that writes one
# page over all of them: `python -m parallel_gut report OUT/task-* --out OUT/report.md` (a
# comparison table of every task's results and each task's plots; parallel_gut/post/report.py).
#
# Usage (on the login node; this script submits the prepare job, the array and the report job):
#   PARAMS=jobs/sweep-example.txt jobs/sweep.sbatch hernia-moderate
#   PARAMS=my-sweep.txt NTASKS=16 MAX_PARALLEL=4 jobs/sweep.sbatch mesentery -log_view
# The parameter file: one task per line, the line's words are passed to `run` as they are
# (e.g. `--set contact.penalty_scale=2 --set geometry.tube.mesh_size_cm=0.3`; split at
# white space, no quoting, so no spaces inside a value); empty lines and lines starting
# with # are skipped and do not count. Task K (from 0) runs the K-th remaining line; the line
# is also written to OUT/task-K.args. Arguments after SCENE go to every task (before the
# line's, so a line's --set wins).
# Knobs (environment):
#   PARAMS       the parameter file
#   OUT          the sweep's folder (default results/sweep-SCENE)
#   NTASKS       ranks per task and of the prepare job (default the header's)
#   MAX_PARALLEL array tasks at once (%N)
#   SETUP        shell commands run first in every job: the site's environment (module load
#                ..., activating a venv; `. ./site-env.sh` for a file)
#   PY           the python to run (default VENV/bin/python, VENV default .venv)
#   TIME         time limit of each task and of the prepare job (default the header's)
#   REPORT_TIME  time limit of the report job (default 00:20:00)
#   PREPARE      1 (default): the prepare job; 0: none, every task makes what it lacks
#   SBATCH_ARGS  extra sbatch options for every job
# The prepare job runs SCENE with the common arguments to one EP step after its warm-up
# (OUT/prepare): the mesh, warm-up and forms every task shares unless its line changes the
# geometry or the EP (such a task makes its own, as before). The tasks start only if it
# succeeded (afterok; a failed prepare cancels them). The report job runs after all tasks
# however they ended (afterany): its page has the tasks that finished, and it lists the
# missing ones (no finished summary.json newer than the submission) with their lines and
# logs, and then fails (exit 1). Each rank runs one thread (OMP_NUM_THREADS=1,
# --cpus-per-task=1).
#SBATCH --job-name=pg-sweep
#SBATCH --ntasks=8
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%x-%A_%a.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
task_lines() { grep -v -e '^[[:space:]]*#' -e '^[[:space:]]*$' "$1" || true; }
sweep_file() { echo "$1/sweep.jobs"; }   # the submission's record (and time stamp)
# split_petsc ARGS...: ours=(the arguments before a bare '--'), petsc=('--' and after), so
# that options of this script go before the part that is PETSc's verbatim.
split_petsc() {
  ours=(); petsc=()
  while [ $# -gt 0 ] && [ "$1" != -- ]; do ours+=("$1"); shift; done
  petsc=("$@")
}
# prepare_window ARGS...: "END DT" -- one EP step (ep.dt_s) after the warm-up's end.
prepare_window() {
  "$PY" -m parallel_gut show "$@" | awk '$1 == "warmup.duration_s" {w = $3}
    $1 == "ep.dt_s" {d = $3} $1 == "time.output_interval_s" {o = $3}
    END {if (d == "") d = o; printf "%.17g %.17g\n", w + d, d}'
}

if [ -n "${SWEEP_STEP:-}" ]; then   # inside a job of the sweep
  scene=${1:?scene}
  shift
  OUT=${OUT:?}
  set +u; eval "${SETUP:-}"; set -u   # the site's environment
  PY=${PY:-$VENV/bin/python}
  export OMP_NUM_THREADS=1 SCOTCH_PTHREAD_NUMBER=1   # one thread per rank
  export SRUN_CPUS_PER_TASK=${SLURM_CPUS_PER_TASK:-1}   # srun does not inherit it (22.05+)
  export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}   # the JIT cache, per user
  split_petsc "$@"
  case $SWEEP_STEP in
  prepare)
    window=$(prepare_window "$scene" ${ours[@]+"${ours[@]}"})
    read -r end dt <<< "$window"
    exec srun "$PY" -m parallel_gut run "$scene" ${ours[@]+"${ours[@]}"} \
      --set time.end_time_s="$end" --set time.output_interval_s="$dt" \
      --set output.fields=false --out "$OUT/prepare" ${petsc[@]+"${petsc[@]}"} ;;
  report)
    record=$(sweep_file "$OUT")
    job_of() { awk -v role="$1" '$1 == role {print $2}' "$record"; }
    # finished DIR: a summary.json of this sweep (newer than its record), not interrupted
    finished() { [ "$1/summary.json" -nt "$record" ] &&
                 ! grep -Eq '"interrupted": *true' "$1/summary.json"; }
    n=$(task_lines "$PARAMS" | wc -l)
    dirs=(); status=0
    prepare=$(job_of prepare)
    array=$(job_of array)
    if [ -n "$prepare" ] && ! finished "$OUT/prepare"; then
      echo "sweep: the prepare job $prepare did not finish (see its log," \
           "slurm-pg-sweep-prepare-$prepare.out): the tasks waiting for it were cancelled" >&2
    fi
    for ((k = 0; k < n; k++)); do
      if finished "$OUT/task-$k"; then
        dirs+=("$OUT/task-$k")
      else
        echo "sweep: task $k missing: no finished $OUT/task-$k/summary.json of this sweep" \
             "(line: $(task_lines "$PARAMS" | sed -n "$((k + 1))p"); job ${array:-?}_$k:" \
             "see its log, slurm-pg-sweep-${array:-JOBID}_$k.out)" >&2
        status=1
      fi
    done
    if [ ${#dirs[@]} -gt 0 ]; then
      "$PY" -m parallel_gut report "${dirs[@]}" --out "$OUT/report.md" || status=$?
    fi
    exit "$status" ;;
  run)
    k=${SLURM_ARRAY_TASK_ID:?not an array task}
    line=$(task_lines "$PARAMS" | sed -n "$((k + 1))p")
    read -ra params <<< "$line"
    printf '%s\n' "$line" > "$OUT/task-$k.args"
    exec srun "$PY" -m parallel_gut run "$scene" ${ours[@]+"${ours[@]}"} \
      ${params[@]+"${params[@]}"} --out "$OUT/task-$k" ${petsc[@]+"${petsc[@]}"} ;;
  esac
  echo "sweep: unknown SWEEP_STEP=$SWEEP_STEP" >&2
  exit 2
fi

# Submission: the prepare job, the array over the parameter file after it, the report job.
scene=${1:?usage: PARAMS=FILE jobs/sweep.sbatch SCENE [run arguments]}
PARAMS=${PARAMS:?PARAMS=FILE: the parameter file, one task per line}
[ -r "$PARAMS" ] || { echo "sweep: cannot read the parameter file $PARAMS" >&2; exit 2; }
n=$(task_lines "$PARAMS" | wc -l)
[ "$n" -gt 0 ] || { echo "sweep: no tasks in $PARAMS" >&2; exit 2; }
OUT=${OUT:-results/sweep-$scene}
mkdir -p "$OUT"
PARAMS=$(realpath "$PARAMS")
read -ra common <<< "${SBATCH_ARGS:-}"
run_opts=()
[ -n "${TIME:-}" ] && run_opts+=(--time="$TIME")
[ -n "${NTASKS:-}" ] && run_opts+=(--ntasks="$NTASKS")
export_vars=ALL,OUT="$OUT",PARAMS="$PARAMS"
submit() { sbatch --parsable ${common[@]+"${common[@]}"} "$@"; }
# the prepare and report jobs are no array tasks: their logs slurm-NAME-JOBID.out
single() { sbatch --parsable --output=slurm-%x-%j.out ${common[@]+"${common[@]}"} "$@"; }
record=$(sweep_file "$OUT")
submitted=$(date +%s.%N)
# note LINE: into the record, whose time stays the submission's (older tasks are not this sweep's)
note() { echo "$*" >> "$record"; touch -d "@$submitted" "$record"; }
: > "$record"
note "# the jobs of the sweep of $scene over $PARAMS, submitted $(date -Is -d "@$submitted")"
after=()
if [ "${PREPARE:-1}" != 0 ]; then
  prepare=$(single --job-name=pg-sweep-prepare ${run_opts[@]+"${run_opts[@]}"} \
    --export="$export_vars",SWEEP_STEP=prepare "$0" "$@")
  note "prepare $prepare"
  after=(--dependency="afterok:$prepare" --kill-on-invalid-dep=yes)
fi
array="0-$((n - 1))${MAX_PARALLEL:+%$MAX_PARALLEL}"
id=$(submit --array="$array" ${run_opts[@]+"${run_opts[@]}"} ${after[@]+"${after[@]}"} \
  --export="$export_vars",SWEEP_STEP=run "$0" "$@")
note "array $id"
report=$(single --ntasks=1 --job-name=pg-sweep-report --time="${REPORT_TIME:-00:20:00}" \
  --dependency="afterany:$id" --export="$export_vars",SWEEP_STEP=report "$0" "$@")
note "report $report"
echo "sweep: ${prepare:+prepare $prepare, }array $id ($n tasks of $PARAMS), report $report" \
     "-> $OUT/report.md"
