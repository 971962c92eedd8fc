"""Named benchmarks: ``python -m parallel_gut bench NAME [--out DIR]``.

Each writes ``NAME.json`` and ``NAME.png`` into the output directory and prints its figures.
"""
from __future__ import annotations

import importlib

from parallel_gut.config import ConfigError

BENCHMARKS = {
    "ep-convergence": "ep_convergence",
    "ep-work-precision": "ep_work_precision",
    "mechanics-solvers": "mechanics_solvers",
    "mechanics-solver-sizes": "mechanics_solver_sizes",
    "hertz": "hertz",
    "contact-search": "contact_search",
    "coupling-multirate": "coupling_multirate",
    "stability": "stability",
    "serial-steps": "serial_steps",
    "cost-model": "cost_model",
    "inflation": "inflation",
    "calibration": "calibration",
    "coupled-convergence": "coupled_convergence",
    # the mesh levels again, on meshes that resolve the limbs' smallest rest gap
    "coupled-convergence-facing-edge": ("coupled_convergence", {"facing_edge": True}),
    # the mechanics every 0.2 s, its peaks at every solve: the time sampling of the peaks
    "coupled-convergence-every2": ("coupled_convergence", {"mechanics_every": 2,
                                                           "meshes": (0.35, 0.25, 0.2)}),
    # the contact facets alone refined at the medium mesh: the pressed strip's resolution
    "contact-resolution": ("coupled_convergence", {"contact_sizes": ()}),
    "mechanics-levers": "mechanics_levers",
}


def run_benchmark(name: str, out_dir: str, comm, quick: bool = False) -> dict:
    if name not in BENCHMARKS:
        raise ConfigError(f"unknown benchmark {name!r} (known: {', '.join(sorted(BENCHMARKS))})")
    module_name, options = BENCHMARKS[name], {}
    if isinstance(module_name, tuple):
        module_name, options = module_name
    module = importlib.import_module(f"{__name__}.{module_name}")
    return module.run(out_dir, comm, quick=quick, **options)
