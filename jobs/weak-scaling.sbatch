#!/bin/bash
# SLURM template: weak scaling of one scene -- about constant mechanics dofs per rank, one
# job per rank count, each on the mesh `python -m parallel_gut scaling weak-mesh N` gives
# (element size H1 N^(-EXPONENT), or MODE=refine: uniform refinement, N = 8^k), then a
# collect job after all of them: OUT/weak-scaling.json + .png (docs/scaling.md).
#
# Usage (on the login node; this script submits itself, once per rank count):
#   RANKS="1 8 64" H1=0.35 C1=0.25 jobs/weak-scaling.sbatch mesentery
#   RANKS="8 16 32 64" EXPONENT=0.3333 H1=0.2 C1=0.14 jobs/weak-scaling.sbatch mesentery
# Arguments: SCENE (or FILE.toml) and anything for `python -m parallel_gut run` (the study's
# mesh sizes come after them and win). Knobs (environment): RANKS, H1 and C1 (the 1-rank
# element size and facing-wall size [cm]; defaults 0.5, 0.35), EXPONENT (0.5 while the wall
# is one cell thick, 1/3 for meshes finer than the wall), MODE (size | refine), OUT (default
# results/weak-SCENE; N ranks -> OUT/nN), SETUP (shell commands run first in every job and
# before the submission's mesh check: module load ..., a venv), PY (the python; default
# VENV/bin/python, VENV default .venv), TIME (time limit of each run; default the header's),
# COLLECT_TIME (the collect job's, default 00:10:00), SBATCH_ARGS (extra sbatch options for
# every job). Each rank count has its own mesh, made by gmsh on rank 0 of its job and cached
# in meshes/ (MODE=refine avoids that), so there is no common prepare job as in
# strong-scaling.sbatch. The collect job runs after all runs however they ended (afterany),
# collects those that finished, lists the missing ones and then fails (exit 1). Each rank
# runs one thread (OMP_NUM_THREADS=1, --cpus-per-task=1).
#SBATCH --job-name=pg-weak
#SBATCH --time=02:00:00
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-%x-%j.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
set +u; eval "${SETUP:-}"; set -u   # the site's environment
PY=${PY:-$VENV/bin/python}
study_file() { echo "$1/weak-scaling.jobs"; }   # the submission's record (and time stamp)
mesh_args() {
  "$PY" -m parallel_gut scaling weak-mesh "$1" --mesh-size-cm "${H1:-0.5}" \
    --contact-mesh-size-cm "${C1:-0.35}" --exponent "${EXPONENT:-0.5}" --mode "${MODE:-size}"
}
if [ -n "${SCALING_STEP:-}" ]; then   # inside a job of the study
  scene=${1:?scene}
  OUT=${OUT:?}
  export OMP_NUM_THREADS=1 SCOTCH_PTHREAD_NUMBER=1   # one thread per rank
  export SRUN_CPUS_PER_TASK=${SLURM_CPUS_PER_TASK:-1}   # srun does not inherit it (22.05+)
  export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}   # the JIT cache, per user
  if [ "$SCALING_STEP" = collect ]; then
    record=$(study_file "$OUT")
    dirs=(); status=0
    for n in $RANKS; do
      summary=$OUT/n$n/summary.json
      if [ "$summary" -nt "$record" ] && ! grep -Eq '"interrupted": *true' "$summary"; then
        dirs+=("$OUT/n$n")
      else
        job=$(awk -v run="n$n" '$1 == run {print $2}' "$record")
        echo "weak-scaling: run n$n missing: no finished $summary of this study" \
             "(job ${job:-?}: see its log, slurm-pg-weak-n$n-${job:-JOBID}.out)" >&2
        status=1
      fi
    done
    if [ ${#dirs[@]} -gt 0 ]; then
      "$PY" -m parallel_gut scaling collect "${dirs[@]}" --out "$OUT/weak-scaling.json" ||
        status=$?
    fi
    exit "$status"
  fi
  read -ra mesh <<< "$(mesh_args "${SLURM_NTASKS:?}")"
  shift
  ours=(); while [ $# -gt 0 ] && [ "$1" != -- ]; do ours+=("$1"); shift; done   # then PETSc's
  exec srun "$PY" -m parallel_gut run "$scene" ${ours[@]+"${ours[@]}"} "${mesh[@]}" \
    --out "$OUT/n$SLURM_NTASKS" "$@"
fi

# Submission: one job per rank count, the collect job after all of them.
scene=${1:?usage: RANKS="1 8 64" jobs/weak-scaling.sbatch SCENE [run arguments]}
RANKS=${RANKS:-"1 2 4 8"}
OUT=${OUT:-results/weak-$scene}
mkdir -p "$OUT"
for n in $RANKS; do mesh_args "$n" > /dev/null; done   # bad knobs fail here, not in a job
read -ra common <<< "${SBATCH_ARGS:-}"
run_time=(); [ -n "${TIME:-}" ] && run_time=(--time="$TIME")
export_vars=ALL,OUT="$OUT",RANKS="$RANKS"
submit() { sbatch --parsable ${common[@]+"${common[@]}"} "$@"; }
record=$(study_file "$OUT")
submitted=$(date +%s.%N)
# note LINE: into the record, whose time stays the submission's (older runs are not this study's)
note() { echo "$*" >> "$record"; touch -d "@$submitted" "$record"; }
: > "$record"
note "# the jobs of the weak-scaling study of $scene, submitted $(date -Is -d "@$submitted")"
ids=()
for n in $RANKS; do
  ids+=("$(submit --ntasks="$n" --exclusive --job-name="pg-weak-n$n" \
    ${run_time[@]+"${run_time[@]}"} --export="$export_vars",SCALING_STEP=run "$0" "$@")")
  note "n$n ${ids[-1]}"
done
dependency=$(IFS=:; echo "afterany:${ids[*]}")
collect=$(submit --ntasks=1 --job-name=pg-weak-collect --time="${COLLECT_TIME:-00:10:00}" \
  --dependency="$dependency" --export="$export_vars",SCALING_STEP=collect "$0" "$@")
note "collect $collect"
echo "weak-scaling: runs ${ids[*]} (ranks $RANKS), collect $collect -> $OUT/weak-scaling.json"
