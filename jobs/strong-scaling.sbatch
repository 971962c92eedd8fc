#!/bin/bash
# SLURM template: strong scaling of one scene -- a prepare job that makes the mesh, the EP
# warm-up and the compiled forms once, one job per rank count after it, then a collect job
# after all of them that writes OUT/strong-scaling.json + .png (`python -m parallel_gut
# scaling collect`, docs/scaling.md).
#
# Usage (on the login node; this script submits itself: prepare, once per rank count, collect):
#   RANKS="16 32 64 128" jobs/strong-scaling.sbatch mesentery --set scene.preset=full
#   OUT=results/strong-full TIME=04:00:00 RANKS="64 128" jobs/strong-scaling.sbatch mesentery
#   SETUP="module load openmpi; source ~/venvs/pg/bin/activate" PY=python \
#     RANKS="16 32" jobs/strong-scaling.sbatch mesentery
# Arguments: SCENE (or FILE.toml) and anything for `python -m parallel_gut run` (--set ...,
# PETSc options such as -log_view). Knobs (environment):
#   RANKS        the rank counts (default "1 2 4 8"); run N ranks goes to OUT/nN
#   OUT          the study's folder (default results/strong-SCENE)
#   SETUP        shell commands run first in every job: the site's environment (module load
#                ..., activating a venv; `. ./site-env.sh` for a file)
#   PY           the python to run (default VENV/bin/python, VENV default .venv)
#   TIME         time limit of each run and of the prepare job (default the header's)
#   COLLECT_TIME time limit of the collect job (default 00:10:00)
#   PREPARE      1 (default): the prepare job; 0: none, every run makes what it lacks
#   PREPARE_RANKS ranks of the prepare job (default the largest of RANKS)
#   SBATCH_ARGS  extra sbatch options for every job, e.g. "--partition=compute --account=xyz"
# The prepare job runs the scene to one EP step after its warm-up (OUT/prepare): gmsh on rank
# 0 makes the mesh into meshes/, the warm-up is stored in checkpoints/, the forms are
# compiled into the JIT cache -- all read by every run, which would otherwise each make them
# at the same time. The runs start only if it succeeded (afterok; a failed prepare cancels
# them). The collect job runs after all runs however they ended (afterany): it collects the
# runs that finished and lists the ones missing (no summary.json newer than the submission,
# or interrupted, e.g. by the time limit) with their log files, and then fails (exit 1).
# Each rank runs one thread (OMP_NUM_THREADS=1, --cpus-per-task=1; raise the latter in
# SBATCH_ARGS to leave cores idle between ranks).
#SBATCH --job-name=pg-strong
#SBATCH --time=02:00:00
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-%x-%j.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
study_file() { echo "$1/strong-scaling.jobs"; }   # the submission's record (and time stamp)

# Inside a job of the study: the site's environment, one thread per rank.
in_job() {
  set +u; eval "${SETUP:-}"; set -u
  PY=${PY:-$VENV/bin/python}
  export OMP_NUM_THREADS=1 SCOTCH_PTHREAD_NUMBER=1
  export SRUN_CPUS_PER_TASK=${SLURM_CPUS_PER_TASK:-1}   # srun does not inherit it (22.05+)
  export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}  # the JIT cache, per user
}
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

if [ -n "${SCALING_STEP:-}" ]; then
  OUT=${OUT:?}
  in_job
  split_petsc "$@"
  case $SCALING_STEP in
  prepare)
    window=$(prepare_window ${ours[@]+"${ours[@]}"})
    read -r end dt <<< "$window"
    exec srun "$PY" -m parallel_gut run ${ours[@]+"${ours[@]}"} --set time.end_time_s="$end" \
      --set time.output_interval_s="$dt" --set output.fields=false --out "$OUT/prepare" \
      ${petsc[@]+"${petsc[@]}"} ;;
  run)
    exec srun "$PY" -m parallel_gut run ${ours[@]+"${ours[@]}"} --out "$OUT/n${SLURM_NTASKS:?}" \
      ${petsc[@]+"${petsc[@]}"} ;;
  collect)
    record=$(study_file "$OUT")
    job_of() { awk -v role="$1" '$1 == role {print $2}' "$record"; }
    # finished DIR: a summary.json of this study (newer than its record), not interrupted
    finished() { [ "$1/summary.json" -nt "$record" ] &&
                 ! grep -Eq '"interrupted": *true' "$1/summary.json"; }
    dirs=(); status=0
    prepare=$(job_of prepare)
    if [ -n "$prepare" ] && ! finished "$OUT/prepare"; then
      echo "strong-scaling: the prepare job $prepare did not finish (see its log," \
           "slurm-pg-strong-prepare-$prepare.out): the runs waiting for it were cancelled" >&2
    fi
    for n in $RANKS; do
      if finished "$OUT/n$n"; then
        dirs+=("$OUT/n$n")
      else
        job=$(job_of "n$n")
        echo "strong-scaling: run n$n missing: no finished $OUT/n$n/summary.json of this" \
             "study (job ${job:-?}: see its log, slurm-pg-strong-n$n-${job:-JOBID}.out)" >&2
        status=1
      fi
    done
    if [ ${#dirs[@]} -gt 0 ]; then
      "$PY" -m parallel_gut scaling collect "${dirs[@]}" --out "$OUT/strong-scaling.json" ||
        status=$?
    fi
    exit "$status" ;;
  esac
  echo "strong-scaling: unknown SCALING_STEP=$SCALING_STEP" >&2
  exit 2
fi

# Submission: the prepare job, one job per rank count after it, the collect job after them.
scene=${1:?usage: RANKS="16 32 64" jobs/strong-scaling.sbatch SCENE [run arguments]}
RANKS=${RANKS:-"1 2 4 8"}
OUT=${OUT:-results/strong-$scene}
mkdir -p "$OUT"
read -ra common <<< "${SBATCH_ARGS:-}"
run_time=(); [ -n "${TIME:-}" ] && run_time=(--time="$TIME")
largest=$(printf '%s\n' $RANKS | sort -n | tail -1)
export_vars=ALL,OUT="$OUT",RANKS="$RANKS"
submit() { sbatch --parsable ${common[@]+"${common[@]}"} "$@"; }
record=$(study_file "$OUT")
submitted=$(date +%s.%N)
# note LINE: into the record, whose time stays the submission's (older runs are not this study's)
note() { echo "$*" >> "$record"; touch -d "@$submitted" "$record"; }
: > "$record"
note "# the jobs of the strong-scaling study of $scene, submitted $(date -Is -d "@$submitted")"
after=()
if [ "${PREPARE:-1}" != 0 ]; then
  prepare=$(submit --ntasks="${PREPARE_RANKS:-$largest}" --job-name=pg-strong-prepare \
    ${run_time[@]+"${run_time[@]}"} --export="$export_vars",SCALING_STEP=prepare "$0" "$@")
  note "prepare $prepare"
  after=(--dependency="afterok:$prepare" --kill-on-invalid-dep=yes)
fi
ids=()
for n in $RANKS; do
  ids+=("$(submit --ntasks="$n" --exclusive --job-name="pg-strong-n$n" \
    ${run_time[@]+"${run_time[@]}"} ${after[@]+"${after[@]}"} \
    --export="$export_vars",SCALING_STEP=run "$0" "$@")")
  note "n$n ${ids[-1]}"
done
dependency=$(IFS=:; echo "afterany:${ids[*]}")
collect=$(submit --ntasks=1 --job-name=pg-strong-collect --time="${COLLECT_TIME:-00:10:00}" \
  --dependency="$dependency" --export="$export_vars",SCALING_STEP=collect "$0" "$@")
note "collect $collect"
echo "strong-scaling: ${prepare:+prepare $prepare, }runs ${ids[*]} (ranks $RANKS)," \
     "collect $collect -> $OUT/strong-scaling.json"
