#!/bin/bash
# SLURM template: weak scaling of one scene -- about constant mechanics dofs per rank, one
# job per rank count, each on the mesh `python -m parallel_gut scaling weak-mesh N` gives
# (element size H1 N^(-EXPONENT), or MODE=refine: uniform refinement, N = 8^k), then a
# collect job after all of them (afterok): OUT/weak-scaling.json + .png (docs/scaling.md).
#
# Usage (on the login node; this script submits itself, once per rank count):
#   RANKS="1 8 64" H1=0.35 C1=0.25 jobs/weak-scaling.sbatch mesentery
#   RANKS="8 16 32 64" EXPONENT=0.3333 H1=0.2 C1=0.14 jobs/weak-scaling.sbatch mesentery
# Arguments: SCENE (or FILE.toml) and anything for `python -m parallel_gut run` (the study's
# mesh sizes come after them and win). Knobs
# (environment): RANKS, H1 and C1 (the 1-rank element size and facing-wall size [cm];
# defaults 0.5, 0.35), EXPONENT (0.5 while the wall is one cell thick, 1/3 for meshes finer
# than the wall), MODE (size | refine), OUT (default results/weak-SCENE; N ranks -> OUT/nN),
# TIME, VENV, SBATCH_ARGS (extra sbatch options for every job). Each rank count's mesh is
# made by gmsh on rank 0 of its job and cached in meshes/ (MODE=refine avoids that).
#SBATCH --job-name=pg-weak
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%x-%j.out
#SBATCH --exclusive
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
mesh_args() {
  "$VENV/bin/python" -m parallel_gut scaling weak-mesh "$1" --mesh-size-cm "${H1:-0.5}" \
    --contact-mesh-size-cm "${C1:-0.35}" --exponent "${EXPONENT:-0.5}" --mode "${MODE:-size}"
}
if [ -n "${SCALING_STEP:-}" ]; then   # inside a job of the study
  scene=${1:?scene}
  OUT=${OUT:?}
  if [ "$SCALING_STEP" = collect ]; then
    dirs=(); for n in $RANKS; do dirs+=("$OUT/n$n"); done
    exec "$VENV/bin/python" -m parallel_gut scaling collect "${dirs[@]}" \
      --out "$OUT/weak-scaling.json"
  fi
  export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}   # the JIT cache, per user
  read -ra mesh <<< "$(mesh_args "${SLURM_NTASKS:?}")"
  shift
  exec srun "$VENV/bin/python" -m parallel_gut run "$scene" "$@" "${mesh[@]}" \
    --out "$OUT/n$SLURM_NTASKS"
fi

# Submission: one job per rank count, the collect job after all of them.
scene=${1:?usage: RANKS="1 8 64" jobs/weak-scaling.sbatch SCENE [run arguments]}
RANKS=${RANKS:-"1 2 4 8"}
OUT=${OUT:-results/weak-$scene}
mkdir -p "$OUT"
for n in $RANKS; do mesh_args "$n" > /dev/null; done   # bad knobs fail here, not in a job
read -ra extra <<< "${SBATCH_ARGS:-}"
[ -n "${TIME:-}" ] && extra+=(--time="$TIME")
ids=()
for n in $RANKS; do
  ids+=("$(sbatch --parsable --ntasks="$n" --job-name="pg-weak-n$n" ${extra[@]+"${extra[@]}"} \
    --export=ALL,SCALING_STEP=run,OUT="$OUT",RANKS="$RANKS" "$0" "$@")")
done
dependency=$(IFS=:; echo "afterok:${ids[*]}")
collect=$(sbatch --parsable --ntasks=1 --job-name=pg-weak-collect --time=00:10:00 \
  --dependency="$dependency" ${extra[@]+"${extra[@]}"} \
  --export=ALL,SCALING_STEP=collect,OUT="$OUT",RANKS="$RANKS" "$0" "$@")
echo "weak-scaling: runs ${ids[*]} (ranks $RANKS), collect $collect -> $OUT/weak-scaling.json"
