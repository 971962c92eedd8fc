"""Checkpoints that survive a kill and restart on another rank count (issue 12, points 2, 3).

* Keys: values saved on one partition come back at the same dofs on another, for every kind
  of space a run checkpoints (blocked P1 with 4 components, rows per node, P2, the mixed
  P2 x P1 space with ghosts): 2 -> 1, 1 -> 2 and 2 -> 3 ranks, to round-off.
* Restart on another rank count: the coarse mesentery scene (EP, activation times, coupling,
  mechanics, contact) written on 2 ranks and continued on 1 and on 4 (oversubscribed), and
  written on 1 and continued on 2, equals the uninterrupted run to 1e-8 (probes and
  activation times); the EP warm-up stored by one rank count is reused by the other.
* Crash safety: a run SIGKILLed at each stage of a checkpoint write (the fault hook of
  io/checkpoint/writer.py, set by tests/fault_launcher.py) leaves a checkpoint -- the new one or the one before -- that restarts
  and continues to the uninterrupted result (1e-10, same rank count); a loop of
  checkpoint writes SIGKILLed at random times always leaves a complete, consistent one; a
  damaged rank file counts as incomplete (the one before is used, or the restart refused).
* A checkpoint of another mesh or scene is refused: exit 2, one ``error:`` line, nothing
  written.

Tests that start ``mpirun`` themselves are marked ``serial`` (conftest.py: skipped inside
an MPI session of more than one rank, where they would run once per rank).
"""
from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import child_env, read_probes, read_summary, run_cli, under_mpirun


COARSE = ["geometry.tube.mesh_size_cm=0.5", "geometry.tube.contact_mesh_size_cm=0.35",
          "output.fields=false", "output.lumen_probes=8", "coupling.mechanics_every=10",
          "warmup.duration_s=20", "time.output_interval_s=1.0",
          "mechanics.newton_rtol=1e-9"]   # compared to 1e-8: Newton well below it
CABLE = ["ep-cable", "--set", "time.end_time_s=3", "--set", "checkpoint.interval_s=1",
         "--set", "output.fields=false"]


def _sets(items):
    return [a for s in items for a in ("--set", s)]


def _assert_continues(resumed, whole, tol):
    """The resumed run's rows equal the uninterrupted run's at the same times, to ``tol``
    relative to the largest value (the paper's pressure columns are about 5 kPa; Newton's
    tolerance is relative)."""
    a, b = read_probes(whole), read_probes(resumed)
    rows = [np.flatnonzero(np.isclose(a[:, 0], t, atol=1e-9)) for t in b[:, 0]]
    assert all(len(r) == 1 for r in rows), (a[:, 0], b[:, 0])
    a = a[[r[0] for r in rows]]
    scale = max(1.0, float(np.max(np.abs(a[:, 1:]))))
    assert np.max(np.abs(b[:, 1:] - a[:, 1:])) <= tol * scale


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error")]


# --------------------------------------------------------------------------------------------
# Keys: the same dofs on every partition (this file is also the script the test runs)
def _spaces_and_values(comm):
    """A small box mesh, the kinds of spaces a run checkpoints, and values that are a function
    of the dof position only (so every partition can tell what it should get back)."""
    import dolfinx.mesh as dm
    from dolfinx import fem
    from parallel_gut import compat
    from parallel_gut.io import checkpoint
    mesh = dm.create_box(comm, [np.zeros(3), np.array([2.0, 1.0, 1.0])], [5, 3, 3],
                         dm.CellType.tetrahedron, ghost_mode=dm.GhostMode.shared_facet)

    def f(x, n=1, shift=0.0):
        rows = [np.sin(3 * x[0]) + 5 * x[1] + (c + 2) * x[2] ** 2 + shift + 10 * c
                for c in range(n)]
        return np.vstack(rows) if n > 1 else rows[0]

    spaces = {"ep": compat.function_space(mesh, "Lagrange", 1, (4,)),
              "p2": compat.function_space(mesh, "Lagrange", 2),
              "mixed": compat.mixed_space(mesh, [("Lagrange", 2, (3,)), ("Lagrange", 1)])}
    ep = fem.Function(spaces["ep"])
    ep.interpolate(lambda x: f(x, 4))
    p2 = fem.Function(spaces["p2"])
    p2.interpolate(f)
    mixed = fem.Function(spaces["mixed"])
    for i, n in ((0, 3), (1, 1)):
        sub, dofs = spaces["mixed"].sub(i).collapse()
        part = fem.Function(sub)
        part.interpolate(lambda x, n=n, i=i: f(x, n, 100.0 * i))
        mixed.x.array[np.asarray(dofs)] = part.x.array
    n_ep = spaces["ep"].dofmap.index_map.size_local
    rows = ep.x.array[:4 * n_ep].reshape(n_ep, 4)[:, :1] * np.arange(1, 17)   # (n, 16)
    owned = {"ep": ep.x.array[:4 * n_ep], "rows": rows,
             "p2": p2.x.array[:spaces["p2"].dofmap.index_map.size_local],
             "mixed": mixed.x.array[:spaces["mixed"].dofmap.index_map.size_local]}
    fields = {"ep": checkpoint.on_dofs(owned["ep"], spaces["ep"]),
              "rows": checkpoint.on_nodes(rows, spaces["ep"]),
              "p2": checkpoint.on_dofs(owned["p2"], spaces["p2"]),
              "mixed": checkpoint.on_dofs(owned["mixed"], spaces["mixed"])}
    local = {"p2": p2.x.array, "mixed": mixed.x.array}     # with ghosts
    return mesh, spaces, fields, owned, local


def _keys_script(mode: str, folder: str) -> None:
    from mpi4py import MPI
    from parallel_gut.io import checkpoint
    comm = MPI.COMM_WORLD
    mesh, spaces, fields, owned, local = _spaces_and_values(comm)
    if mode == "save":
        checkpoint.save(folder, comm, fields, {"t": 1.0, "scene": "keys"}, mesh=mesh)
        return
    stored = checkpoint.reader(folder, comm, mesh, scene="keys")
    err = {"ep": np.abs(stored.field("ep", spaces["ep"]) - owned["ep"]),
           "rows": np.abs(stored.field("rows", spaces["ep"]) - owned["rows"]),
           "p2": np.abs(stored.field("p2", spaces["p2"], ghosts=True) - local["p2"]),
           "mixed": np.abs(stored.field("mixed", spaces["mixed"], ghosts=True) - local["mixed"])}
    err = {k: comm.allreduce(float(np.max(v, initial=0.0)), op=MPI.MAX) for k, v in err.items()}
    if comm.rank == 0:
        print(json.dumps({"errors": err, "same_partition": stored.same_partition,
                          "written_on": stored.meta["ranks"]}), flush=True)


def _script(args, cwd, ranks=1, timeout=300):
    return subprocess.run(under_mpirun([sys.executable, __file__, *args], ranks), cwd=cwd,
                          env=child_env(), capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.parametrize("written, read", [(2, 1), (1, 2), (2, 3)])
def test_saved_values_come_back_at_the_same_dofs_on_another_partition(tmp_path, written, read):
    folder = str(tmp_path / "checkpoint")
    saved = _script(["keys", "save", folder], tmp_path, ranks=written)
    assert saved.returncode == 0, saved.stderr[-3000:]
    loaded = _script(["keys", "load", folder], tmp_path, ranks=read)
    assert loaded.returncode == 0, loaded.stderr[-3000:]
    report = json.loads(loaded.stdout.strip().splitlines()[-1])
    assert report["written_on"] == written and not report["same_partition"]
    # values are those of the same dof (interpolation round-off only; a wrong dof is O(1))
    assert max(report["errors"].values()) < 1e-12, report


# --------------------------------------------------------------------------------------------
# Restart on another rank count: the coupled scene, and the EP alone through its slow waves
SCENES = {"mesentery": (COARSE, 21.0, 23.0),
          "ep-tube": (COARSE[:3] + ["time.output_interval_s=1.0"], 5.0, 12.0)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Each of SCENES on 1 and 2 ranks: uninterrupted, and stopped (its checkpoint) at the
    restart time."""
    base = tmp_path_factory.mktemp("ranks")
    done = {}
    for scene, (sets, t_stop, t_end) in SCENES.items():
        for ranks in (1, 2):
            for name, end in (("whole", t_end), ("part", t_stop)):
                out = base / f"{scene}-{name}{ranks}"
                result = run_cli([scene, *_sets(sets + [f"time.end_time_s={end}"]),
                                  "--out", str(out)], base, ranks=ranks)
                assert result.returncode == 0, result.stderr[-3000:]
                done[scene, name, ranks] = out
    return base, done


def _first_activations(folder) -> np.ndarray:
    return np.array([p["first_activation_s"] for p in read_summary(folder)["results"]["probes"]],
                    dtype=float)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.serial
@pytest.mark.parametrize("scene, written, continued", [
    ("mesentery", 2, 1), ("mesentery", 1, 2), ("mesentery", 2, 4),
    ("ep-tube", 2, 1), ("ep-tube", 1, 2)])
def test_a_restart_on_another_rank_count_equals_the_uninterrupted_run(runs, scene, written,
                                                                      continued):
    base, done = runs
    sets, t_stop, t_end = SCENES[scene]
    resumed = base / f"{scene}-resumed{written}to{continued}"
    result = run_cli([scene, *_sets(sets + [f"time.end_time_s={t_end}"]),
                      "--restart", str(done[scene, "part", written] / "checkpoint"),
                      "--out", str(resumed)], base, ranks=continued)
    assert result.returncode == 0, result.stderr[-3000:]
    meta = json.loads((done[scene, "part", written] / "checkpoint" / "meta.json").read_text())
    assert meta["ranks"] == written and read_summary(resumed)["ranks"] == continued
    assert read_summary(resumed)["time_window_s"] == pytest.approx([t_stop, t_end])
    for ranks in (1, 2):          # the uninterrupted run on either rank count
        whole = done[scene, "whole", ranks]
        _assert_continues(resumed, whole, 1e-8)
        a, b = _first_activations(whole), _first_activations(resumed)
        assert np.allclose(a, b, rtol=0, atol=1e-8, equal_nan=True), (a, b)
        if scene == "ep-tube":    # crossings restored from before the restart, and after it
            assert np.nanmin(b) < t_stop < np.nanmax(b)
        if scene == "mesentery":
            ha = read_summary(whole)["results"]["mechanics"]["history"]
            hb = read_summary(resumed)["results"]["mechanics"]["history"]
            assert np.allclose([h["max_displacement_cm"] for h in hb],
                               [h["max_displacement_cm"] for h in ha[-len(hb):]],
                               rtol=0, atol=1e-8)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.serial
def test_the_warm_up_is_stored_once_for_every_rank_count(runs):
    _, done = runs
    one, two = (read_summary(done["mesentery", "whole", r])["warmup"] for r in (1, 2))
    assert one["folder"] == two["folder"]
    assert two["reused"]                          # written by (at least) the 1-rank run
    meta = json.loads(Path(two["folder"], "meta.json").read_text())
    assert meta["format"] == 2 and meta["t"] == 20.0


# --------------------------------------------------------------------------------------------
# Crash safety
@pytest.fixture(scope="module")
def cable(tmp_path_factory):
    """ep-cable to 3 s with checkpoints at 1, 2 and 3 s, uninterrupted."""
    base = tmp_path_factory.mktemp("cable")
    result = run_cli([*CABLE, "--out", str(base / "whole")], base)
    assert result.returncode == 0, result.stderr[-3000:]
    return base / "whole"


# stage of the 2nd checkpoint write (t = 2 s) -> (what is left, the time a restart starts at)
STAGES = {"files": ("checkpoint", 1.0),       # new rank files written, no meta.json yet
          "meta": ("checkpoint", 1.0),        # new one complete, not swapped in
          "moved": ("checkpoint.previous", 1.0),   # old one moved aside, new one not in place
          "swapped": ("checkpoint", 2.0)}     # new one in place, old one not yet removed


@pytest.mark.slow
@pytest.mark.parametrize("stage", sorted(STAGES))
def test_a_run_killed_during_a_checkpoint_write_restarts(tmp_path, cable, stage):
    out = tmp_path / "killed"
    killed = run_cli([*CABLE, "--out", str(out)], tmp_path, fault=["--kill", f"{stage}:2"])
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-3000:]
    partial = Path(f"{out}.partial")
    left, t_restart = STAGES[stage]
    assert (partial / left / "meta.json").is_file()
    resumed = run_cli([*CABLE, "--restart", str(partial / "checkpoint"),
                       "--out", str(tmp_path / "resumed")], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    said = [ln for ln in resumed.stderr.splitlines() if ln.startswith("note:")]
    assert (len(said) == 1 and "checkpoint.previous" in said[0]) == (left != "checkpoint")
    assert read_summary(tmp_path / "resumed")["time_window_s"][0] == pytest.approx(t_restart)
    _assert_continues(tmp_path / "resumed", cable, 1e-10)


@pytest.mark.slow
@pytest.mark.serial
def test_a_two_rank_run_killed_during_a_checkpoint_write_restarts(tmp_path, cable):
    out = tmp_path / "killed"
    killed = run_cli([*CABLE, "--out", str(out)], tmp_path, ranks=2,
                     fault=["--kill", "moved:2"])
    assert killed.returncode != 0
    partial = Path(f"{out}.partial")
    assert not (partial / "checkpoint").exists()
    resumed = run_cli([*CABLE, "--restart", str(partial / "checkpoint"),
                       "--out", str(tmp_path / "resumed")], tmp_path, ranks=2)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    _assert_continues(tmp_path / "resumed", cable, 1e-8)


@pytest.mark.slow
def test_a_damaged_checkpoint_falls_back_to_the_one_before(tmp_path, cable):
    """A rank file whose size differs from the one meta.json records (truncated, damaged)
    makes the checkpoint incomplete: the restart says so and uses .previous; with no
    .previous it is refused (exit 2, one error line)."""
    import shutil
    shutil.copytree(cable / "checkpoint", tmp_path / "checkpoint")
    rank_file = next(p for p in (tmp_path / "checkpoint").iterdir() if p.name.startswith("rank0"))
    data = next(p for p in ([rank_file] if rank_file.is_file() else rank_file.rglob("data*")))
    data.write_bytes(data.read_bytes()[:-8])
    refused = run_cli([*CABLE, "--restart", str(tmp_path / "checkpoint"),
                       "--out", str(tmp_path / "refused")], tmp_path)
    assert refused.returncode == 2 and len(_errors(refused.stderr)) == 1, refused.stderr
    assert "incomplete" in _errors(refused.stderr)[0]
    shutil.copytree(cable / "checkpoint", tmp_path / "checkpoint.previous")
    resumed = run_cli([*CABLE, "--set", "time.end_time_s=4", "--restart",
                       str(tmp_path / "checkpoint"), "--out", str(tmp_path / "resumed")],
                      tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    said = [ln for ln in resumed.stderr.splitlines() if ln.startswith("note:")]
    assert len(said) == 1 and "checkpoint.previous" in said[0] and "incomplete" in said[0]
    assert read_summary(tmp_path / "resumed")["time_window_s"] == pytest.approx([3.0, 4.0])


def _loop_script(folder: str, delay_s: float) -> None:
    """Checkpoint writes in a loop, each continuing from the last complete one (values: the
    write's number everywhere), every stage of a write slowed down by ``delay_s`` (the
    writer's fault hook); prints the number of each write once it returned."""
    from mpi4py import MPI
    from fault_launcher import make_fault_hook
    from parallel_gut.io import checkpoint
    checkpoint.writer.fault_hook = make_fault_hook(delay_s=delay_s)
    comm = MPI.COMM_SELF
    mesh, spaces, fields, owned, _ = _spaces_and_values(comm)
    i = 0
    if checkpoint.exists(folder):
        stored = checkpoint.reader(folder, comm, mesh, scene="loop")
        i = stored.meta["i"]
        assert np.all(stored.field("mixed", spaces["mixed"]) == i)
    while True:
        i += 1
        arrays = {"mixed": checkpoint.on_dofs(np.full(len(owned["mixed"]), float(i)),
                                              spaces["mixed"]),
                  "rows": checkpoint.on_nodes(np.full_like(owned["rows"], float(i)),
                                              spaces["ep"])}
        checkpoint.save(folder, comm, arrays, {"i": i, "scene": "loop"}, mesh=mesh)
        print(f"saved {i}", flush=True)


@pytest.mark.slow
def test_checkpoint_writes_killed_at_random_times_leave_a_consistent_one(tmp_path):
    """Six processes, each SIGKILLed at a random time while it writes checkpoints (each
    write slowed down by the writer's fault hook): the checkpoint left is always complete, holds one
    write's values throughout, and is the last write that returned or the one after it."""
    from mpi4py import MPI
    from parallel_gut.io import checkpoint
    folder = tmp_path / "checkpoint"
    rng = random.Random(12)
    interrupted = 0
    for _ in range(6):
        log = tmp_path / "log.txt"
        with open(log, "w") as out:
            proc = subprocess.Popen([sys.executable, __file__, "loop", str(folder), "0.02"],
                                    cwd=tmp_path, env=child_env(),
                                    stdout=out, stderr=subprocess.PIPE, text=True)
        start = time.monotonic()
        while "saved" not in log.read_text():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() - start < 120
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.3))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        proc.stderr.close()
        last = int(log.read_text().split()[-1])
        interrupted += any(folder.parent.glob("checkpoint.tmp-*")) or not folder.exists() \
            or Path(f"{folder}.previous").exists()
        mesh, spaces, *_ = _spaces_and_values(MPI.COMM_SELF)
        stored = checkpoint.reader(folder, MPI.COMM_SELF, mesh, scene="loop")
        i = stored.meta["i"]
        assert i in (last, last + 1)
        assert np.all(stored.field("mixed", spaces["mixed"]) == i)
        assert np.all(stored.field("rows", spaces["ep"]) == i)
    assert interrupted >= 1       # at least one kill landed inside a write


# --------------------------------------------------------------------------------------------
# Another mesh or scene
@pytest.mark.slow
@pytest.mark.parametrize("change, message", [
    (["geometry.slab.cells_along=50"], "another mesh"),
    (["scene.name=other"], "scene 'ep-cable'")])
def test_a_checkpoint_of_another_mesh_or_scene_is_refused(tmp_path, cable, change, message):
    out = tmp_path / "refused"
    result = run_cli([*CABLE, *_sets(change), "--restart", str(cable / "checkpoint"),
                      "--out", str(out)], tmp_path)
    assert result.returncode == 2, result.stderr[-3000:]
    errors = _errors(result.stderr)
    assert len(errors) == 1 and message in errors[0], result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert not out.exists() and not Path(f"{out}.partial").exists()


def test_a_missing_checkpoint_is_refused(tmp_path):
    result = run_cli([*CABLE, "--restart", str(tmp_path / "nothing"),
                      "--out", str(tmp_path / "out")], tmp_path)
    assert result.returncode == 2
    errors = _errors(result.stderr)
    assert len(errors) == 1 and "no complete checkpoint" in errors[0], result.stderr


if __name__ == "__main__":      # the scripts the tests above run in subprocesses
    if sys.argv[1] == "keys":
        _keys_script(sys.argv[2], sys.argv[3])
    elif sys.argv[1] == "loop":
        _loop_script(sys.argv[2], float(sys.argv[3]))
