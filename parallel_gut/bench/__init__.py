"""Named benchmarks: ``python -m parallel_gut bench NAME [--out DIR]``; ``bench list`` names
them, one line each.

Each writes ``NAME.json`` and ``NAME.png`` into the output directory and prints its figures.
"""
from __future__ import annotations

import importlib

from parallel_gut.config import ConfigError

#: name -> (module in this package, keyword options of its ``run``, one-line description).
BENCHMARKS = {
    "ep-convergence": ("ep_convergence", {}, "EP: spatial L2 rate of P1, temporal rates of "
                       "each scheme, order of the activation times on ep-cable"),
    "ep-work-precision": ("ep_work_precision", {}, "EP: error against wall time for the "
                          "time integrators on ep-cable"),
    "mechanics-solvers": ("mechanics_solvers", {}, "mechanics: the Newton-Krylov loop "
                          "before and after issue 11, lever by lever, coarse mesentery"),
    "mechanics-solver-sizes": ("mechanics_solver_sizes", {}, "mechanics: direct LU against "
                               "the Schur fieldsplit preconditioner over mesh sizes"),
    "hertz": ("hertz", {}, "contact: the Hertz benchmark over mesh sizes, penalty against "
              "augmented Lagrangian, search frequency"),
    "contact-search": ("contact_search", {}, "contact: gap computation time, k-d tree "
                       "against brute force, with the MPI gather/scatter"),
    "coupling-multirate": ("coupling_multirate", {}, "coupling: accuracy and time of "
                           "updating the mechanics every N EP steps"),
    "stability": ("stability", {}, "where the default coupled scene's solvers hold and "
                  "fail, one parameter at a time (docs/stability.md)"),
    "serial-steps": ("serial_steps", {}, "the steps that run on one rank, timed against the "
                     "mesh size"),
    "cost-model": ("cost_model", {}, "a cost model calibrated on runs made here, projected "
                   "to the full preset"),
    "inflation": ("inflation", {}, "mechanics: the element ladder against Rivlin's inflated "
                  "tube"),
    "calibration": ("calibration", {}, "can one activation law give both of the paper's "
                    "peak displacements?"),
    # the default's beta recalibrated: its cases run anew, the rest of the sweep kept
    "calibration-beta": ("calibration", {"recalibrate": True},
                         "bench calibration's beta 0.45 / 0.48 (default) / 0.5 run anew, the "
                         "rest kept from docs/bench/calibration.json: the beta that gives the "
                         "paper's 0.85 cm on today's default"),
    "coupled-convergence": ("coupled_convergence", {}, "the coupled scene's figures over a "
                            "ladder of meshes, EP steps, coupling and penalty levels"),
    # the mesh levels again, on meshes that resolve the limbs' smallest rest gap
    "coupled-convergence-facing-edge": ("coupled_convergence", {"facing_edge": True},
                                        "coupled-convergence on meshes with the facing edge "
                                        "(the smallest rest gap resolved)"),
    # the mechanics every 0.2 s, its peaks at every solve: the time sampling of the peaks
    "coupled-convergence-every2": ("coupled_convergence", {"mechanics_every": 2,
                                                           "meshes": (0.35, 0.25, 0.2)},
                                   "coupled-convergence with the mechanics every 2 EP steps: "
                                   "the time sampling of the peaks"),
    # the contact facets alone refined at the medium mesh: the pressed strip's resolution
    "contact-resolution": ("coupled_convergence", {"contact_sizes": ()},
                           "coupled-convergence with only the contact facets refined at the "
                           "medium mesh"),
    "work-precision-coupled": ("work_precision_coupled", {}, "the coupled scene: wall time "
                               "against error for P1-P1 and P2-P1 walls over mesh sizes"),
    "work-precision-presets": ("work_precision_coupled", {"presets_only": True},
                               "every preset's discretisation as a point of "
                               "work-precision-coupled, merged into its JSON as a series "
                               "of its own"),
    "mechanics-levers": ("mechanics_levers", {}, "mechanics and EP: each cost lever alone "
                         "against the default on the coarse mesentery window"),
    "mef": ("mef", {}, "mechano-electric feedback: healthy and severe-hernia scenes with the "
            "stretch-activated current off and on over g_sac (period, delay, cost)"),
    "ablation": ("ablation", {}, "the pathologies' added mechanisms (ring, abdominal "
                 "springs, zero contractility, tie) off one at a time over the paper window"),
}


def describe() -> dict[str, str]:
    """{benchmark name: its one-line description}, by name."""
    return {name: BENCHMARKS[name][2] for name in sorted(BENCHMARKS)}


def run_benchmark(name: str, out_dir: str, comm, quick: bool = False) -> dict:
    if name not in BENCHMARKS:
        raise ConfigError(f"unknown benchmark {name!r} (known: {', '.join(sorted(BENCHMARKS))}"
                          "; 'bench list' describes them)")
    module_name, options, _ = BENCHMARKS[name]
    module = importlib.import_module(f"{__name__}.{module_name}")
    return module.run(out_dir, comm, quick=quick, **options)
