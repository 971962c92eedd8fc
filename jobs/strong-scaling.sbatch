#!/bin/bash
# SLURM template: strong scaling of one scene -- one job per rank count, then a collect job
# that runs after all of them (afterok) and writes OUT/strong-scaling.json + .png
# (`python -m parallel_gut scaling collect`, docs/scaling.md).
#
# Usage (on the login node; this script submits itself, once per rank count):
#   RANKS="16 32 64 128" jobs/strong-scaling.sbatch mesentery --set scene.preset=full
#   OUT=results/strong-full TIME=04:00:00 RANKS="64 128" jobs/strong-scaling.sbatch mesentery
# Arguments: SCENE (or FILE.toml) and anything for `python -m parallel_gut run` (--set ...,
# PETSc options such as -log_view). Knobs (environment): RANKS (rank counts), OUT (study
# folder, default results/strong-SCENE; run N ranks goes to OUT/nN), TIME (time limit per
# run; default the header's), VENV (default .venv), SBATCH_ARGS (extra sbatch options for
# every job, e.g. "--partition=compute --account=xyz"). Submit the largest rank count's
# mesh once beforehand (or run the smallest job first): the mesh is made by gmsh on rank 0
# and cached in meshes/, the EP warm-up in checkpoints/, and both are read by every job.
#SBATCH --job-name=pg-strong
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%x-%j.out
#SBATCH --exclusive
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
if [ -n "${SCALING_STEP:-}" ]; then   # inside a job of the study
  scene=${1:?scene}
  OUT=${OUT:?}
  if [ "$SCALING_STEP" = collect ]; then
    dirs=(); for n in $RANKS; do dirs+=("$OUT/n$n"); done
    exec "$VENV/bin/python" -m parallel_gut scaling collect "${dirs[@]}" \
      --out "$OUT/strong-scaling.json"
  fi
  export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}   # the JIT cache, per user
  exec srun "$VENV/bin/python" -m parallel_gut run "$@" --out "$OUT/n${SLURM_NTASKS:?}"
fi

# Submission: one job per rank count, the collect job after all of them.
scene=${1:?usage: RANKS="16 32 64" jobs/strong-scaling.sbatch SCENE [run arguments]}
RANKS=${RANKS:-"1 2 4 8"}
OUT=${OUT:-results/strong-$scene}
mkdir -p "$OUT"
read -ra extra <<< "${SBATCH_ARGS:-}"
[ -n "${TIME:-}" ] && extra+=(--time="$TIME")
ids=()
for n in $RANKS; do
  ids+=("$(sbatch --parsable --ntasks="$n" --job-name="pg-strong-n$n" ${extra[@]+"${extra[@]}"} \
    --export=ALL,SCALING_STEP=run,OUT="$OUT",RANKS="$RANKS" "$0" "$@")")
done
dependency=$(IFS=:; echo "afterok:${ids[*]}")
collect=$(sbatch --parsable --ntasks=1 --job-name=pg-strong-collect --time=00:10:00 \
  --dependency="$dependency" ${extra[@]+"${extra[@]}"} \
  --export=ALL,SCALING_STEP=collect,OUT="$OUT",RANKS="$RANKS" "$0" "$@")
echo "strong-scaling: runs ${ids[*]} (ranks $RANKS), collect $collect -> $OUT/strong-scaling.json"
