#!/usr/bin/env bash
# Weak scaling of one scene on this machine: about constant mechanics dofs per rank, the
# mesh chosen from the rank count by `python -m parallel_gut scaling weak-mesh N` (element
# size h = H1 N^(-EXPONENT) on the U-tube; docs/scaling.md says why 1/2 here), then
# `scaling collect` -> OUT/weak-scaling.json + .png.
#   scaling/weak.sh mesentery "1 2 4 8" --set warmup.duration_s=20 --set time.end_time_s=24
#   AGREE="2 4 8" scaling/weak.sh mesentery "1 2 4 8" ...   # + 1-rank runs of those meshes
# Arguments: SCENE, the rank counts (one word, quoted), then anything for `run` (the
# study's mesh sizes come after them and win).
# Environment: PY, OUT (default results/weak-SCENE), MPIRUN, H1 (default 0.5 cm) and C1
# (facing walls, default 0.35 cm) the 1-rank sizes, EXPONENT (default 0.5), MODE (size;
# `refine` = uniform refinement of the H1 mesh, ranks 1, 8, 64, ...), AGREE: rank counts
# whose mesh is also run on 1 rank (OUT/nN-1rank), for the agreement with 1 rank.
# COLLECT_OUT: the study's JSON (default OUT/weak-scaling.json; the PNG goes beside it).
# Rank counts above the cores run with --oversubscribe (counts only, not timings).
# The same study as a SLURM job: jobs/weak-scaling.sbatch.
set -euo pipefail
scene=${1:?usage: scaling/weak.sh SCENE \"1 2 4 ...\" [run arguments]}
ranks=${2:-"1 2"}
shift 2 || shift $#
PY=${PY:-.venv/bin/python}
MPIRUN=${MPIRUN:-mpirun}
out=${OUT:-results/weak-$scene}
cores=$(nproc)
mesh_args() {
  "$PY" -m parallel_gut scaling weak-mesh "$1" --mesh-size-cm "${H1:-0.5}" \
    --contact-mesh-size-cm "${C1:-0.35}" --exponent "${EXPONENT:-0.5}" --mode "${MODE:-size}"
}
mkdir -p "$out"
dirs=(); refs=()
for n in $ranks; do
  read -ra mesh <<< "$(mesh_args "$n")"
  extra=(); [ "$n" -gt "$cores" ] && extra=(--oversubscribe)
  if [ "$n" -gt 1 ] && [[ " ${AGREE:-} " == *" $n "* ]]; then   # first: it stores the warm-up
    echo "weak: the $n-rank mesh on 1 rank -> $out/n$n-1rank" >&2
    "$PY" -m parallel_gut run "$scene" "$@" "${mesh[@]}" --out "$out/n$n-1rank"
    refs+=(--reference "$out/n$n-1rank")
  fi
  echo "weak: $scene on $n ranks (${mesh[*]}) -> $out/n$n" >&2
  $MPIRUN -n "$n" ${extra[@]+"${extra[@]}"} "$PY" -m parallel_gut run "$scene" "$@" \
    "${mesh[@]}" --out "$out/n$n"
  dirs+=("$out/n$n")
done
"$PY" -m parallel_gut scaling collect "${dirs[@]}" ${refs[@]+"${refs[@]}"} \
  --out "${COLLECT_OUT:-$out/weak-scaling.json}"
