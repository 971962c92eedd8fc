#!/bin/bash
# SLURM template: one scene of parallel_gut on N MPI ranks.
#   sbatch --ntasks=64 jobs/run-scene.sbatch mesentery --set geometry.tube.mesh_size_cm=0.15
# Extra arguments go to `python -m parallel_gut` (scene or TOML file, --set, PETSc options).
#SBATCH --job-name=parallel_gut
#SBATCH --ntasks=8
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%x-%j.out
# Send SIGTERM 5 minutes before the limit (for checkpoints taken on SIGTERM).
#SBATCH --signal=B:TERM@300
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
VENV=${VENV:-.venv}
OUT=${OUT:-results/${SLURM_JOB_NAME:-run}-${SLURM_JOB_ID:-local}}
# Keep the JIT cache per user on shared file systems.
export XDG_CACHE_HOME=${XDG_CACHE_HOME:-$HOME/.cache}
# Mesh generation happens once, on rank 0; the mesh is then cached in meshes/.
srun "$VENV/bin/python" -m parallel_gut run "$@" --out "$OUT"
