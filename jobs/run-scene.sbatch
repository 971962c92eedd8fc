#!/bin/bash
# SLURM template: one scene of parallel_gut on N MPI ranks, continued across time limits.
#   sbatch --ntasks=64 jobs/run-scene.sbatch mesentery --set geometry.tube.mesh_size_cm=0.15
# Extra arguments go to `python -m parallel_gut run` (scene or TOML file, --set, PETSc options).
#
# Time limit: 5 minutes before it SLURM sends SIGUSR1 to every task (`--signal` without `B:`
# reaches the tasks, not just this script); the run finishes the step it is in, writes
# OUT/checkpoint and a summary with "interrupted": true, and exits with status 75. The job
# then requeues itself (same job id and options; this log is appended to) and the next run
# continues from that checkpoint into OUT.cont1, then OUT.cont2, ... -- each a complete
# output directory for its stretch of time. At most MAX_REQUEUES continuations: the count
# is kept in the file OUT.requeues (a requeue for another reason, e.g. a node failure,
# repeats the current stretch from the same checkpoint). A run stopped before its warm-up
# (meshing, setting up) also exits 75 but has no checkpoint: the job is not requeued.
# Environment: SETUP (shell commands run first, in every stretch: the site's environment,
# e.g. "module load openmpi; source ~/venvs/pg/bin/activate", or ". ./site-env.sh"), PY (the
# python; default VENV/bin/python, VENV default .venv), OUT (default
# results/JOBNAME-JOBID), MAX_REQUEUES (default 5). Each rank runs one thread
# (OMP_NUM_THREADS=1, --cpus-per-task=1).
#SBATCH --job-name=parallel_gut
#SBATCH --ntasks=8
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%x-%j.out
#SBATCH --open-mode=append
#SBATCH --requeue
#SBATCH --signal=USR1@300
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
set +u; eval "${SETUP:-}"; set -u   # the site's environment
VENV=${VENV:-.venv}
PY=${PY:-$VENV/bin/python}
OUT=${OUT:-results/${SLURM_JOB_NAME:-run}-${SLURM_JOB_ID:-local}}
MAX_REQUEUES=${MAX_REQUEUES:-5}
EX_TEMPFAIL=75   # the run was interrupted and wrote a checkpoint (parallel_gut/failures.py)
# Keep the JIT cache per user on shared file systems.
export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}
# One thread per rank (BLAS, OpenMP, PT-Scotch's partitioner): the ranks fill the cores.
export OMP_NUM_THREADS=1 SCOTCH_PTHREAD_NUMBER=1
export SRUN_CPUS_PER_TASK=${SLURM_CPUS_PER_TASK:-1}   # srun does not inherit it (22.05+)

# Which stretch of the run this is: 0 the first, n the n-th continuation.
mkdir -p "$(dirname "$OUT")"
n=$(cat "$OUT.requeues" 2>/dev/null || echo 0)
if [ "$n" -eq 0 ]; then
  dir=$OUT
  restart=()
else
  if [ "$n" -eq 1 ]; then prev=$OUT; else prev=$OUT.cont$((n - 1)); fi
  dir=$OUT.cont$n
  restart=(--restart "$prev/checkpoint")
fi

# The run's own options go before a bare '--' of the arguments (after it, all is PETSc's).
ours=(); while [ $# -gt 0 ] && [ "$1" != -- ]; do ours+=("$1"); shift; done
# Mesh generation happens once, on rank 0; the mesh is then cached in meshes/.
status=0
srun "$PY" -m parallel_gut run ${ours[@]+"${ours[@]}"} ${restart[@]+"${restart[@]}"} \
  --out "$dir" "$@" || status=$?

if [ "$status" -eq "$EX_TEMPFAIL" ] && [ ! -e "$dir/checkpoint/meta.json" ]; then
  # stopped before the warm-up (meshing, setting up): nothing to continue from
  echo "run-scene: stopped before the run had a state to keep (no $dir/checkpoint);" \
       "not requeued: submit the job again" >&2
elif [ "$status" -eq "$EX_TEMPFAIL" ]; then
  if [ "$n" -ge "$MAX_REQUEUES" ]; then
    echo "run-scene: interrupted again after $n continuations (MAX_REQUEUES=$MAX_REQUEUES);" \
         "continue by hand with --restart $dir/checkpoint" >&2
  else
    echo $((n + 1)) > "$OUT.requeues"
    echo "run-scene: interrupted; requeueing job ${SLURM_JOB_ID:-?} to continue from" \
         "$dir/checkpoint (continuation $((n + 1)) of at most $MAX_REQUEUES)" >&2
    if scontrol requeue "${SLURM_JOB_ID:?}"; then
      exit 0
    fi
    echo "$n" > "$OUT.requeues"
    echo "run-scene: scontrol requeue failed; continue by hand with --restart" \
         "$dir/checkpoint" >&2
  fi
fi
exit "$status"
