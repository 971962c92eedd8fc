"""Command line: ``python -m parallel_gut [run] [SCENE | FILE.toml] [OPTIONS] [-- PETSC_OPTIONS]``.

OPTIONS: ``--out DIR``, ``--set KEY=VALUE`` (repeated), ``--restart CHECKPOINT``, ``-v``, and
PETSc options (below).

Other commands: ``scenes`` (list the built-in scenes), ``show SCENE [--set k=v]`` (every key
of the resolved configuration with its value and unit), ``bench NAME [--out DIR]`` and
``bench list``, ``report DIR... [--out FILE.md]`` (Markdown with plots and a comparison
table), ``scaling collect DIR... [--out FILE.json]`` (a scaling study: docs/scaling.md),
``results [--preset NAME]`` (the five paper scenes side by side: :func:`results_page`);
``--version``.

PETSc options (``-ep_ts_type beuler``, ``-snes_monitor``, ``-log_view``) go to the PETSc
options database, which is initialised with them before anything else is imported: every
argument after a bare ``--``, and before it each single-dash option with the value that
follows it -- unless that token is one of ours (a command, scene, benchmark, ``.toml`` file
or existing path: ``-snes_monitor ep-cable`` runs ep-cable). The rule is
parallel_gut/petsc_args.py's. At the end of a command, each PETSc option given that nothing
used is reported on one ``warning:`` line (a misspelling would otherwise pass in silence).

The FFCx/JIT compiler's build log is hidden (a first run prints one line saying that forms
are being compiled); ``-v``/``--verbose`` shows it.

Bad input (unknown scene, missing file, unknown key, wrong type, value out of range, a mesh
that cannot be built or would not fit in memory, an output directory that cannot be written)
gives one ``error:`` line and exit status 2 on every rank, with no traceback and no output
directory (an earlier complete one stays). An error that only one rank sees ends every rank
(MPI_Abort), never a hang: see :func:`_leave`.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
import traceback
from pathlib import Path

from parallel_gut import petsc_args
from parallel_gut.failures import EXIT_BUG, EXIT_INPUT  # exit statuses: parallel_gut/failures.py

COMMANDS = ("run", "show", "scenes", "bench", "report", "results", "scaling")
#: Words of ours that are never a PETSc option's value (besides scene and benchmark names).
_WORDS = frozenset(COMMANDS + ("list", "collect", "weak-mesh"))


def _is_ours(token: str) -> bool:
    """Whether ``token`` is one of our positional arguments (never a PETSc option's value):
    a command, a built-in scene or benchmark, a ``.toml`` file or an existing path."""
    from parallel_gut.bench import BENCHMARKS
    from parallel_gut.config import builtin_scenes
    return (token in _WORDS or token in builtin_scenes() or token in BENCHMARKS
            or token.endswith(".toml") or Path(token).exists())


def split_petsc_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(our arguments, the PETSc options) of ``argv``: parallel_gut/petsc_args.py's rule."""
    return petsc_args.split(argv, _is_ours)


class _QuietCompiler(logging.Filter):
    """Drops the INFO records of the form compiler's C builds (setuptools logs every gcc
    call on the root logger) and says once, on rank 0, that forms are being compiled. The
    build redirects sys.stdout, hence sys.__stderr__."""

    def __init__(self, rank: int):
        super().__init__()
        self.rank, self.said = rank, False

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.WARNING:
            return True
        if not self.said and "libffcx_" in record.getMessage():
            self.said = True
            if self.rank == 0:
                sys.__stderr__.write("compiling forms (first run on this machine only)...\n")
                sys.__stderr__.flush()
        return False


PETSC_HELP = """\
PETSc options: every argument after a bare '--' goes to PETSc as it is. Before '--', a
single-dash option (-snes_monitor, -ep_ts_type bdf, -log_view) goes to PETSc with the token
after it as its value, unless that token starts with '-' (a negative number is a value) or
is ours: a command, scene or benchmark name, a .toml file or an existing path. So
'-snes_monitor ep-cable' runs ep-cable; a value that is such a name goes after '--'
('ep-cable -- -viewer_binary_filename results'). The solvers read prefixed options (-ep_*,
-mech_*); each option given that nothing used is reported at the end on a 'warning:' line."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m parallel_gut",
                                description=__doc__.split("\n")[0].replace("``", ""),
                                epilog=PETSC_HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true",
                   help="show the form compiler's build log")
    p.add_argument("--version", action="store_true",
                   help="print the version of parallel_gut, dolfinx, PETSc, UFL and gmsh")
    sub = p.add_subparsers(dest="command")
    run = sub.add_parser("run", help="run a scene (the default command)", epilog=PETSC_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scene", nargs="?", default=None, help="built-in scene or TOML file")
    run.add_argument("--out", default=None, help="output directory (default results/SCENE)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override one config key, e.g. --set time.end_time_s=30")
    run.add_argument("--restart", default=None, metavar="CHECKPOINT",
                     help="continue from a checkpoint directory (DIR/checkpoint of an earlier "
                          "run of the same scene and mesh, on any number of ranks)")
    show = sub.add_parser("show", help="print a scene's resolved configuration: every key "
                                       "with its value and unit")
    show.add_argument("scene", nargs="?", default=None, help="built-in scene or TOML file")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="override one config key, as for run")
    sub.add_parser("scenes", help="list the built-in scenes")
    bench = sub.add_parser("bench", help="run a named benchmark ('bench list': the names)")
    bench.add_argument("name", help="benchmark name, or 'list'")
    bench.add_argument("--out", default=None, help="output directory (default results/bench)")
    bench.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    report = sub.add_parser("report", help="Markdown page with plots from run directories")
    report.add_argument("runs", nargs="+", help="run directories (with summary.json)")
    report.add_argument("--out", default="results/report.md", help="Markdown file to write")
    _add_scaling(sub)
    results = sub.add_parser("results", help="run the five paper scenes and write their "
                                             "comparison page")
    results.add_argument("--out", default=None, help="Markdown file to write (default: "
                         "docs/results.md for the paper preset, else docs/results-PRESET.md); "
                         "a page of another preset is never replaced")
    results.add_argument("--runs", default="results", help="where the scene runs live")
    results.add_argument("--preset", default="coarse",
                         help="resolution preset of the runs: coarse (default), medium, full "
                              "(docs/accuracy.md)")
    return p


def _add_scaling(sub) -> None:
    scaling = sub.add_parser("scaling", help="scaling studies (docs/scaling.md): 'collect "
                                             "DIR...' -> JSON + PNG; 'weak-mesh N' the weak "
                                             "study's --set arguments on N ranks")
    scaling.add_argument("action", choices=("collect", "weak-mesh"))
    scaling.add_argument("runs", nargs="+", help="collect: run directories; weak-mesh: ranks")
    scaling.add_argument("--out", default="results/scaling.json", help="JSON to write (and "
                         "the PNG beside it)")
    scaling.add_argument("--reference", action="append", default=[], metavar="DIR",
                         help="collect: a run of one of the meshes on fewer ranks, for the "
                              "agreement only")
    scaling.add_argument("--mesh-size-cm", type=float, default=0.5,
                         help="weak-mesh: the 1-rank element size h_1 [cm]")
    scaling.add_argument("--contact-mesh-size-cm", type=float, default=0.35,
                         help="weak-mesh: the 1-rank facing-wall element size [cm]")
    scaling.add_argument("--mode", default="size", choices=("size", "refine"),
                         help="weak-mesh: h = h_1 N^(-exponent), or uniform refinement")
    scaling.add_argument("--exponent", type=float, default=0.5,
                         help="weak-mesh: h = h_1 N^(-exponent) (1/2: the wall one cell "
                              "thick; 1/3 for meshes finer than the wall)")


_FAILURE: list[str] = []      # this rank's last error message (for _leave)


def _fail(comm, message: str) -> int:
    """One ``error:`` line (on rank 0; every rank is expected to fail alike) and exit 2."""
    _FAILURE.append(message)
    if comm.rank == 0:
        print(f"error: {message}", file=sys.stderr, flush=True)
    return EXIT_INPUT


def _command(ours: list[str]) -> str:
    """The command our arguments ask for: ``run`` unless the first names another."""
    words = [a for a in ours if a not in ("-v", "--verbose")] or ["run"]
    return words[0] if words[0] in COMMANDS + ("-h", "--help", "--version") else "run"


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status (parallel_gut/failures.py) on every rank.
    A run notes stop signals from here on (parallel_gut/io/signals.py), before PETSc, MPI
    and dolfinx are imported: whenever one comes, the run ends cleanly with status 75."""
    argv = sys.argv[1:] if argv is None else list(argv)
    ours, petsc = split_petsc_args(argv)
    from parallel_gut.io import signals
    with signals.handled() if _command(ours) == "run" else contextlib.nullcontext():
        return _initialised(argv, ours, petsc)


def _initialised(argv: list[str], ours: list[str], petsc: list[str]) -> int:
    """PETSc (with its options, before anything else imports it) and MPI initialised, the
    command run, and every rank ended by :func:`_leave`."""
    import petsc4py
    petsc4py.init([sys.argv[0]] + petsc)
    from mpi4py import MPI
    from parallel_gut.io import provenance
    provenance.record_command_line(argv, petsc)
    comm = MPI.COMM_WORLD
    exit_comm = comm.Dup()
    status = EXIT_BUG
    try:
        status = _main(ours, comm)
    except Exception:                  # a bug: the traceback, then every rank ends
        if comm.size == 1:
            raise
        print(f"error (rank {comm.rank}): uncaught exception", file=sys.stderr, flush=True)
        traceback.print_exc()
        sys.stderr.flush()
    if status != EXIT_INPUT:           # after bad input nothing ran that could use them
        petsc_args.warn_unused(petsc, comm.rank)
    return _leave(exit_comm, status)


def _main(ours: list[str], comm) -> int:
    verbose = any(a in ("-v", "--verbose") for a in ours)
    command = _command(ours)
    ours = [a for a in ours if a not in ("-v", "--verbose")]
    if verbose:  # the compiler's records go to the root logger, which may have no handler
        logging.basicConfig(level=logging.INFO, stream=sys.__stderr__)
    else:
        logging.getLogger().addFilter(_QuietCompiler(comm.rank))
    if command == "run" and ours[:1] != ["run"]:
        ours = ["run"] + ours
    try:
        args = _parser().parse_args(ours)
    except SystemExit as exc:  # argparse printed its one-line usage error
        return EXIT_INPUT if exc.code else 0
    if args.version:
        if comm.rank == 0:
            from parallel_gut.io.provenance import version_line
            print(version_line(), flush=True)
        return 0
    from parallel_gut.config import ConfigError
    from parallel_gut.mesh import GeometryError
    try:
        if args.command != "run":
            return _COMMANDS[args.command](args, comm)
    except (ConfigError, GeometryError) as err:
        return _fail(comm, str(err))
    return _start_run(args, comm)


def _scenes(args, comm) -> int:
    """``scenes``: each built-in scene with its description, then the presets' notes."""
    from parallel_gut.config import builtin_scenes, load, preset_notes
    if comm.rank == 0:
        for name in sorted(builtin_scenes()):
            print(f"{name:20s} {load(str(name)).scene.description}")
        notes = preset_notes("mesentery")
        print("\npresets of the coupled scenes (--set scene.preset=NAME; docs/accuracy.md):")
        for preset, note in notes.items():
            print(f"  {preset:8s} {note}")
    return 0


def _show(args, comm) -> int:
    """``show SCENE [--set k=v]``: the resolved configuration (parallel_gut/config_listing.py)."""
    from parallel_gut.config import load
    from parallel_gut.config_listing import lines
    text = lines(load(args.scene, args.set))      # a bad key: ConfigError on every rank
    if comm.rank == 0:
        print("\n".join(text), flush=True)
    return 0


def _bench(args, comm) -> int:
    """``bench NAME``, or ``bench list``: one line per benchmark."""
    from parallel_gut.bench import describe, run_benchmark
    if args.name == "list":
        if comm.rank == 0:
            for name, description in describe().items():
                print(f"{name:34s} {description}")
        return 0
    run_benchmark(args.name, args.out or "results/bench", comm, quick=args.quick)
    return 0


def _report(args, comm) -> int:
    if comm.rank == 0:
        from parallel_gut.post.report import write
        print(f"wrote {write(args.runs, args.out)}")
    return 0


def results_page(preset: str) -> Path:
    """The page ``results`` writes without ``--out``: docs/results.md for the paper preset
    (the paper's experiments over the paper's window: the page the docs cite),
    docs/results-PRESET.md for every other (docs/results-coarse.md for the default)."""
    preset = preset or "coarse"
    return Path("docs/results.md" if preset == "paper" else f"docs/results-{preset}.md")


def _page_conflict(page: Path, preset: str) -> str | None:
    """Why ``results`` must not write ``page``: it is a page of another preset (whose runs
    may have taken hours), or no results page at all; None if it may."""
    from parallel_gut.post.results import recorded_preset
    if not page.exists():
        return None
    recorded = recorded_preset(page) if page.is_file() else None
    if recorded is None:
        return f"results: {page} exists and is not a results page (it records no preset); " \
               "choose another --out"
    if recorded != preset:
        return f"results: {page} is the page of preset {recorded!r}, not {preset!r}; it is " \
               "not replaced: choose another --out"
    return None


def _results(args, comm) -> int:
    """``results``: refuses (exit 2, before any run) to replace a page of another preset,
    then runs the scenes and writes the page; a scene's numerical failure is exit 3."""
    from parallel_gut.failures import EXIT_NUMERICAL, NumericalFailure
    from parallel_gut.bench.paper_results import write as write_results
    page = Path(args.out) if args.out else results_page(args.preset)
    error = comm.bcast(_page_conflict(page, args.preset or "coarse") if comm.rank == 0
                       else None, root=0)
    if error:
        return _fail(comm, error)
    try:
        page = write_results(page, args.runs, comm, preset=args.preset)
    except NumericalFailure as failure:   # one scene failed: exit 3 as `run` does
        if comm.rank == 0:
            print(f"failed: results: {failure} (step {failure.step}, t = "
                  f"{failure.time_s:g} s); the scenes that completed are kept in "
                  f"{args.runs}, the page is not written", file=sys.stderr, flush=True)
        return EXIT_NUMERICAL
    if comm.rank == 0:
        print(f"wrote {page}")
    return 0


def _scaling_command(args, comm) -> int:
    if comm.rank == 0:
        _scaling(args)
    return 0


def _start_run(args, comm) -> int:
    """``run``: the configuration, the mesh's memory and the output directory are checked on
    every rank alike before anything is built (one rank's error is every rank's)."""
    from parallel_gut.config import ConfigError, load
    from parallel_gut.mesh.estimate import check_memory
    from parallel_gut.io.output import OutputError, check_writable
    from parallel_gut.mesh import GeometryError
    cfg, error = None, None
    try:
        cfg = load(args.scene, args.set)
    except (ConfigError, GeometryError) as err:
        error = str(err)
    error = next((e for e in comm.allgather(error) if e), None)
    if error:
        return _fail(comm, error)
    try:
        check_memory(cfg, comm)
        check_writable(args.out or f"results/{cfg.scene.name}", comm)
    except (ConfigError, OutputError) as err:
        return _fail(comm, str(err))
    return _run(cfg, args, comm)


_COMMANDS = {"show": _show, "scenes": _scenes, "bench": _bench, "report": _report,
             "results": _results, "scaling": _scaling_command}


def _scaling(args) -> None:
    """``scaling collect DIR... [--reference DIR] [--out FILE]`` and ``scaling weak-mesh N``
    (parallel_gut/post/scaling.py)."""
    from parallel_gut.config import ConfigError
    from parallel_gut.post import scaling
    if args.action == "weak-mesh":
        if len(args.runs) != 1 or not args.runs[0].isdigit():
            raise ConfigError("scaling weak-mesh: give one rank count, e.g. 'weak-mesh 8'")
        print(" ".join(scaling.weak_mesh_sets(int(args.runs[0]), args.mesh_size_cm,
                                              args.contact_mesh_size_cm, args.mode,
                                              args.exponent)))
        return
    out = scaling.write(args.runs, args.out, args.reference)
    print(f"wrote {out} and {out.with_suffix('.png')}")


#: How long a rank that failed waits at the end for the others before it aborts them all.
EXIT_WAIT_S = 30.0


def _leave(exit_comm, status: int) -> int:
    """Every rank ends here. A rank that failed (status != 0) waits at most EXIT_WAIT_S for
    the others (a non-blocking barrier on a communicator of its own, so that it cannot
    match a collective of the model's); if they do not come -- they are waiting inside a
    collective for this rank -- it ends them all with MPI_Abort(status): never a hang. The
    failure stays one ``error`` line: rank 0 printed its own already (:func:`_fail`), so it
    says it aborts on a ``note`` line; another rank prints its message with it."""
    if exit_comm.size == 1:
        return status
    request = exit_comm.Ibarrier()
    deadline = time.monotonic() + EXIT_WAIT_S
    while not request.Test():
        if status != 0 and time.monotonic() > deadline:
            printed = bool(_FAILURE) and exit_comm.rank == 0
            what = f"{_FAILURE[-1]}; " if _FAILURE and not printed else ""
            print(f"{'note' if printed else 'error'} (rank {exit_comm.rank}): {what}the other "
                  f"ranks did not end within {EXIT_WAIT_S:g} s of this rank's failure; "
                  "aborting all ranks", file=sys.stderr, flush=True)
            exit_comm.Abort(status)
        time.sleep(0.01)
    return status


def _run(cfg, args, comm) -> int:
    """Run the scene; map each way a run can end to its exit status (parallel_gut.failures)."""
    from parallel_gut import simulation
    from parallel_gut.config import ConfigError
    from parallel_gut.failures import (EXIT_INTERRUPTED, EXIT_NUMERICAL, Interrupted,
                                       NumericalFailure, Stopped)
    from parallel_gut.io.checkpoint import CheckpointError, find as find_checkpoint
    from parallel_gut.io.output import OutputError
    from parallel_gut.mesh import GeometryError
    out = args.out or f"results/{cfg.scene.name}"
    if args.restart is not None:
        try:
            find_checkpoint(args.restart)   # or its .previous after an interrupted write
        except CheckpointError as err:
            return _fail(comm, f"--restart {err}")
    try:
        summary = simulation.run_scene(cfg, out, comm, restart=args.restart)
    except (ConfigError, GeometryError, CheckpointError) as err:
        return _fail(comm, str(err))
    except NumericalFailure as failure:
        if comm.rank == 0:
            kept = (f"last good state in {out}/checkpoint"
                    if Path(out, "checkpoint", "meta.json").exists() else "no checkpoint kept")
            print(f"failed: {failure} (step {failure.step}, t = {failure.time_s:g} s, "
                  f"{failure.quantity}); {kept}", file=sys.stderr, flush=True)
        return EXIT_NUMERICAL
    except (Interrupted, Stopped) as stop:   # a stop signal, with or without a checkpoint
        if comm.rank == 0:
            print(stop.line(), file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except OutputError as err:  # unwritable or full output directory (io/output.py); if
        return _fail(comm, str(err))  # only some ranks saw it, _leave ends the others
    except Exception as err:  # a failure on one rank must not leave the others waiting
        print(f"error (rank {comm.rank}): {type(err).__name__}: {err}", file=sys.stderr, flush=True)
        comm.Abort(1)
    if comm.rank == 0:
        wall = summary["phases"]["total"]["wall_s"]
        print(f"done: {cfg.scene.name} in {wall:.1f} s -> {out}/summary.json", flush=True)
    return 0
