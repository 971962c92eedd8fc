#!/usr/bin/env bash
# Strong scaling of one scene: the same problem on 1, 2, 4, ... ranks; each run's summary.json
# holds the wall time per phase (geometry, setup, warmup, ep, mechanics, output).
#   scaling/strong.sh mesentery "1 2 4 8" --set geometry.tube.mesh_size_cm=0.15
# On a 2-core laptop only 1 and 2 are meaningful, and problems below ~1e5 dofs mostly measure
# communication; on a cluster submit it through jobs/run-scene.sbatch-like allocations.
set -euo pipefail
scene=${1:?scene}; ranks=${2:-"1 2"}; shift 2 || true
PY=${PY:-.venv/bin/python}
out=${OUT:-results/scaling-$scene}
mkdir -p "$out"
for n in $ranks; do
  mpirun -n "$n" "$PY" -m parallel_gut run "$scene" --out "$out/n$n" "$@"
done
"$PY" - "$out" $ranks <<'PY'
import json, sys
out, ranks = sys.argv[1], sys.argv[2:]
rows = []
for n in ranks:
    s = json.load(open(f"{out}/n{n}/summary.json"))
    rows.append({"ranks": int(n), **{k: v["wall_s"] for k, v in s["phases"].items()}})
base = rows[0]["total"]
for r in rows:
    r["speedup"] = base / r["total"]
json.dump(rows, open(f"{out}/strong.json", "w"), indent=1)
for r in rows:
    print(f"{r['ranks']:4d} ranks: total {r['total']:8.1f} s, speed-up {r['speedup']:.2f}")
PY
