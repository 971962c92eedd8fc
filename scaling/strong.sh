#!/usr/bin/env bash
# Strong scaling of one scene on this machine: the same problem on each rank count (mpirun),
# then `python -m parallel_gut scaling collect` -> OUT/strong-scaling.json + .png (speed-up,
# efficiency, phases per log stage, Krylov its per Newton, contact records per rank, memory).
#   scaling/strong.sh mesentery "1 2"                      # the default scene, 1 and 2 ranks
#   scaling/strong.sh mesentery "1 2 4" --set geometry.tube.mesh_size_cm=0.25
# Arguments: SCENE, the rank counts (one word, quoted), then anything for `run` (--set ...,
# PETSc options). Environment: PY (default .venv/bin/python), OUT (default
# results/strong-SCENE), MPIRUN (default mpirun), COLLECT_OUT (the study's JSON, default
# OUT/strong-scaling.json; the PNG goes beside it). Rank counts above the cores (nproc) run
# with --oversubscribe: their timings mean nothing, their counts do. The first run of a
# mesh makes it (gmsh) and its EP warm-up and stores both; the speed-up of the coupled
# window leaves them out. The same study as a SLURM job: jobs/strong-scaling.sbatch.
set -euo pipefail
scene=${1:?usage: scaling/strong.sh SCENE \"1 2 ...\" [run arguments]}
ranks=${2:-"1 2"}
shift 2 || shift $#
PY=${PY:-.venv/bin/python}
MPIRUN=${MPIRUN:-mpirun}
out=${OUT:-results/strong-$scene}
cores=$(nproc)
mkdir -p "$out"
dirs=()
for n in $ranks; do
  extra=(); [ "$n" -gt "$cores" ] && extra=(--oversubscribe)
  echo "strong: $scene on $n ranks -> $out/n$n" >&2
  $MPIRUN -n "$n" ${extra[@]+"${extra[@]}"} "$PY" -m parallel_gut run "$scene" --out "$out/n$n" "$@"
  dirs+=("$out/n$n")
done
"$PY" -m parallel_gut scaling collect "${dirs[@]}" --out "${COLLECT_OUT:-$out/strong-scaling.json}"
