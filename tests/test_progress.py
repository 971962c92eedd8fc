"""Progress lines: every phase is announced as it begins, and each phase's ETA comes from
its own rate, so that a fast warm-up or a slow set-up does not distort the window's."""
from __future__ import annotations

import io
import re

import pytest
from mpi4py import MPI

from conftest import run_cli
from parallel_gut.io.progress import Progress, hms


def test_hms():
    assert hms(0) == "0:00:00"
    assert hms(59.6) == "0:01:00"
    assert hms(3723) == "1:02:03"
    assert hms(float("nan")) == "--:--:--"


def test_each_phase_has_its_own_rate():
    """A fake clock: a warm-up of 100 simulated s in 10 s of wall, then a window 10x slower
    per simulated second. The window's ETA halfway is the window's own remaining time
    (100 s), not one from the run's mean rate."""
    now = [0.0]
    out = io.StringIO()
    progress = Progress(MPI.COMM_SELF, clock=lambda: now[0], stream=out)
    progress.begin("warm-up", 0.0, 100.0)
    now[0] = 5.0
    progress.update(50.0)
    assert progress.last_eta_s == pytest.approx(5.0)
    now[0] = 10.0
    progress.begin("window", 100.0, 120.0)
    now[0] = 110.0                                  # 10 simulated s in 100 s of wall
    progress.update(110.0)
    assert progress.last_eta_s == pytest.approx(100.0)
    assert "ETA 0:01:40" in out.getvalue().splitlines()[-1]
    assert [ln.split()[0] for ln in out.getvalue().splitlines()] == [
        "warm-up", "warm-up", "window", "window"]


def test_lines_are_throttled_but_the_first_and_last_kept():
    now = [0.0]
    out = io.StringIO()
    progress = Progress(MPI.COMM_SELF, clock=lambda: now[0], stream=out, min_interval_s=5.0)
    progress.begin("warm-up", 0.0, 10.0)
    for k in range(1, 11):
        now[0] = float(k)
        progress.update(float(k))
    lines = out.getvalue().splitlines()[1:]
    assert [float(ln.split()[3]) for ln in lines] == [1.0, 6.0, 10.0]


_LINE = re.compile(r"^(?P<phase>\S+(?: up)?)\s+t =\s+(?P<t>[\d.]+) / [\d.]+ s \| elapsed "
                   r"(?P<h>\d+):(?P<m>\d\d):(?P<s>\d\d) \| ETA (?P<eta>[\d:]+|--:--:--)")


def _seconds(text: str) -> float:
    h, m, s = (int(x) for x in text.split(":"))
    return 3600 * h + 60 * m + s


@pytest.mark.serial
@pytest.mark.slow
def test_a_run_announces_its_phases_and_the_first_window_eta_holds(tmp_path):
    """ep-tube with a 20 s warm-up (computed, not reused) and a 200 s window (about 15 s of
    wall on a quiet 2-core machine: long against the ETA's 1 s resolution): meshing,
    setting up, warm-up and window are announced in that order, from the first line on;
    the window's first ETA is within 50 % of the window time that then remained."""
    proc = run_cli(["ep-tube", "--set", "warmup.duration_s=20", "--set", "warmup.reuse=false",
                    "--set", "time.end_time_s=220", "--set", "time.output_interval_s=5",
                    "--set", "output.fields=false", "--out", str(tmp_path / "run")], tmp_path,
                   timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    announced = [ln.split()[0] for ln in lines if ln.endswith("...")]
    assert announced[:4] == ["meshing", "setting", "warm-up", "window"], lines[:6]
    assert lines[0].startswith("meshing")
    window = [m for m in map(_LINE.match, lines) if m and m["phase"] == "window"]
    assert len(window) == 40
    first, last = window[0], window[-1]
    elapsed = [_seconds(f"{m['h']}:{m['m']}:{m['s']}") for m in (first, last)]
    remaining = elapsed[1] - elapsed[0]
    assert remaining >= 5, "too short a window to judge an ETA"
    assert abs(_seconds(first["eta"]) - remaining) <= 0.5 * remaining, (first.string,
                                                                         last.string)
