"""Compare two sets of scene runs (see run_scenes.sh): summary results and probe series.

    python tests/regression/compare_runs.py BEFORE AFTER [--rtol 1e-10]

For every run directory RANKS/SCENE in BEFORE with a summary.json, the same directory in
AFTER must exist; every number under the summary's "results" (wall times, memory and
timing counters excluded) must agree to ``rtol`` relative, and every probes.csv column to
``rtol`` relative to the column's largest magnitude. Counters of solver work (iterations,
searches; see WORK_COUNTERS) are reported beside, not gated. Prints one line per run and the
worst difference; exit status 1 if any run differs.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

# Keys that measure the machine (or the checkout, host and command: "provenance"), not the
# answer.
IGNORED = ("wall", "rss", "MiB", "folder", "versions", "provenance", "_s_total", "time_s")
# Counters of solver work, not of the answer; reported, not gated:
# - Krylov/Newton iteration counts move by one now and then between two runs of the SAME code
#   (measured: krylov_its_per_newton 2.2 % apart in two 1-rank runs of mechanics-activation on
#   one mesh, probes 6e-13 apart): numpy's SIMD reductions depend on memory alignment, so
#   fibres and spring fields carry 1e-16 noise, and a Krylov solve near its tolerance takes
#   one iteration more or less;
# - contact searches: the architecture refactor (issue 8) dropped a search that repeated the
#   previous one at the same displacement (its result was bit-identical), so these fall.
WORK_COUNTERS = ("krylov_its", "newton_its", "linear_its", "nonlinear_its", "krylov_its_per_newton",
                 "contact.updates", "contact.records_sent", "contact.records_unpruned")


def _ignored(key: str) -> bool:
    return any(part in key for part in IGNORED)


def _work_counter(path: str) -> bool:
    return any(path.endswith(name) for name in WORK_COUNTERS)


def compare_counters(a: dict, b: dict) -> tuple[float, str]:
    """The largest relative difference among the work counters (not gated)."""
    na, nb = dict(_numbers(a.get("results", {}))), dict(_numbers(b.get("results", {})))
    diffs = [(_rel(na[k], nb[k]), k) for k in set(na) & set(nb) if _work_counter(k)]
    return max(diffs, default=(0.0, ""))


def _numbers(obj, path=""):
    """(path, value) for every number in a JSON tree, ignoring machine-dependent keys."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not _ignored(str(k)):
                yield from _numbers(v, f"{path}.{k}" if path else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(obj, bool) or obj is None or isinstance(obj, str):
        yield path, obj
    elif isinstance(obj, (int, float)):
        yield path, float(obj)


def _rel(a, b) -> float:
    if a is None or b is None or isinstance(a, str) or isinstance(b, str):
        return 0.0 if a == b else math.inf
    if math.isnan(a) and math.isnan(b):
        return 0.0
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else abs(a - b) / scale


def compare_summaries(a: dict, b: dict) -> tuple[float, str]:
    na, nb = dict(_numbers(a.get("results", {}))), dict(_numbers(b.get("results", {})))
    worst, where = 0.0, ""
    for key in sorted(k for k in set(na) | set(nb) if not _work_counter(k)):
        if key not in na or key not in nb:
            return math.inf, f"{key} only in {'before' if key in na else 'after'}"
        d = _rel(na[key], nb[key])
        if d > worst:
            worst, where = d, key
    return worst, where


def _read_csv(path: Path) -> tuple[list, list]:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], [[float(x) if x not in ("", "nan") else math.nan for x in r] for r in rows[1:]]


def compare_probes(a: Path, b: Path) -> tuple[float, str]:
    (ha, ra), (hb, rb) = _read_csv(a), _read_csv(b)
    if ha != hb or len(ra) != len(rb):
        return math.inf, "probes.csv columns or rows differ"
    worst, where = 0.0, ""
    for j, name in enumerate(ha):
        col_a, col_b = [r[j] for r in ra], [r[j] for r in rb]
        scale = max((abs(x) for x in col_a + col_b if not math.isnan(x)), default=0.0)
        for x, y in zip(col_a, col_b):
            if math.isnan(x) != math.isnan(y):
                return math.inf, f"{name}: NaN in one run only"
            if scale > 0 and not math.isnan(x) and abs(x - y) / scale > worst:
                worst, where = abs(x - y) / scale, name
    return worst, where


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    p.add_argument("--rtol", type=float, default=1e-10)
    args = p.parse_args(argv)
    failed = 0
    for summary in sorted(args.before.glob("*/*/summary.json")):
        run = summary.parent.relative_to(args.before)
        other = args.after / run / "summary.json"
        if not other.exists():
            print(f"{run}: MISSING in {args.after}")
            failed += 1
            continue
        a, b = json.loads(summary.read_text()), json.loads(other.read_text())
        d_sum, w_sum = compare_summaries(a, b)
        d_work, w_work = compare_counters(a, b)
        d_csv, w_csv = (0.0, "")
        if (summary.parent / "probes.csv").exists():
            d_csv, w_csv = compare_probes(summary.parent / "probes.csv",
                                          other.parent / "probes.csv")
        ok = d_sum <= args.rtol and d_csv <= args.rtol
        failed += not ok
        print(f"{str(run):28s} {'ok  ' if ok else 'DIFF'} summary {d_sum:.1e} ({w_sum or '-'}), "
              f"probes {d_csv:.1e} ({w_csv or '-'}); work counters {d_work:.1e} "
              f"({w_work.rsplit('.', 1)[-1] or '-'})")
    print("all equal" if not failed else f"{failed} run(s) differ", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
